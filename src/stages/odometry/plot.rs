//! Report figures drawn with `plotters`: trajectories seen from above (equal scale on both
//! axes), translational relative pose error over time, and its mean ± std per method.
//!
//! PNG text is rasterised from the bundled DejaVu Sans (`assets/fonts/`, compiled in and
//! registered with plotters' `ab_glyph` font backend; no system font is looked up) and the
//! pixels are encoded with fixed PNG settings, so the same inputs give the same bytes on every
//! machine and at any thread count. SVG text is left to the viewer: the files name the font
//! family (`DejaVu Sans`, falling back to `sans-serif`) rather than embedding glyphs.

use std::ops::Range;
use std::sync::Once;

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::ImageEncoder as _;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::{CoordTranslate, Shift};
use plotters::element::{EmptyElement, PathElement, Rectangle, Text};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{FontStyle, RGBColor, ShapeStyle, TextStyle};
use ugv_algo::traj::metrics::PairRule;

use super::drive::DriveResult;

/// DejaVu Sans 2.37 (see `assets/fonts/README.md`).
const FONT: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");

/// The name the bundled font is registered under. plotters' SVG backend writes this string as
/// each text's `font-family`, so a viewer draws SVG text with DejaVu Sans where it is installed
/// and with its own sans-serif otherwise; only the PNG is drawn from the bundled file.
const FAMILY: &str = "DejaVu Sans, sans-serif";

/// Method colours (colour-blind friendly, Okabe–Ito), in method order; ground truth is black.
const COLORS: [RGBColor; 7] = [
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 158, 115),
    RGBColor(213, 94, 0),
    RGBColor(204, 121, 167),
    RGBColor(0, 114, 178),
    RGBColor(240, 228, 66),
];
const GRID: RGBColor = RGBColor(221, 221, 221);

/// Text sizes in pixels (plotters' font size: the font's line height).
const TITLE_PX: f64 = 24.0;
const DESC_PX: f64 = 22.0;
const TICK_PX: f64 = 20.0;
const LEGEND_PX: f64 = 21.0;
const VALUE_PX: f64 = 20.0;

/// Layout in pixels: the title strip, the margins around the chart and the label areas
/// (tick labels plus axis description) below and left of the plotting area.
const TITLE_H: u32 = 40;
const MARGIN: u32 = 12;
const X_LABELS_H: u32 = 62;
const Y_LABELS_W: u32 = 90;
/// Legend: swatch length, gaps, row height.
const SWATCH: i32 = 30;
const GAP: i32 = 10;
const ROW: i32 = 30;

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        if plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_err() {
            panic!("the bundled DejaVu Sans does not parse");
        }
    });
}

fn font(px: f64) -> TextStyle<'static> {
    (FAMILY, px).into_font().color(&BLACK)
}

/// One line of a line chart.
struct Series {
    name: String,
    color: RGBColor,
    width: u32,
    pts: Vec<(f64, f64)>,
}

/// One bar of a bar chart: mean ± std.
struct Bar {
    name: String,
    color: RGBColor,
    mean: f64,
    std: f64,
}

enum Kind {
    Lines {
        /// Data range on each axis (widened to equal scale when `equal`).
        x: (f64, f64),
        y: (f64, f64),
        equal: bool,
        xdesc: String,
        ydesc: String,
        series: Vec<Series>,
    },
    Bars {
        ydesc: String,
        bars: Vec<Bar>,
    },
}

/// A figure, rendered to SVG or PNG on demand.
pub struct Plot {
    w: u32,
    h: u32,
    title: String,
    kind: Kind,
}

/// A round step (1, 2 or 5 × 10^k) giving about `target` intervals over `span`.
fn nice_step(span: f64, target: f64) -> f64 {
    let raw = span.max(1e-9) / target;
    let mag = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw * (1.0 - 1e-9))
        .unwrap_or(10.0 * mag)
}

/// Multiples of `step` in `[a, b]`.
fn ticks(a: f64, b: f64, step: f64) -> Vec<f64> {
    let mut out = Vec::new();
    let mut k = (a / step - 1e-9).ceil();
    while k * step <= b + 1e-9 * step {
        out.push(if k == 0.0 { 0.0 } else { k * step });
        k += 1.0;
    }
    out
}

/// Decimals that tell ticks `step` apart.
fn decimals(step: f64) -> usize {
    (-step.log10().floor()).max(0.0) as usize
}

fn label(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        s.trim_start_matches('-').into()
    } else {
        s
    }
}

/// A linear axis over `[lo, hi]` with grid lines and labels at `ticks` (plotters'
/// `with_key_points` would drop the label formatter).
#[derive(Clone)]
struct Axis {
    lo: f64,
    hi: f64,
    ticks: Vec<f64>,
}

impl Ranged for Axis {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        RangedCoordf64::from(self.lo..self.hi).map(v, limit)
    }

    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        // Only bold points (grid lines and labels); no light lines in between.
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.ticks.clone()
        }
    }

    fn range(&self) -> Range<f64> {
        self.lo..self.hi
    }
}

/// An axis over `[lo, hi]` with ticks every `step`.
fn axis(lo: f64, hi: f64, step: f64) -> Axis {
    Axis {
        lo,
        hi,
        ticks: ticks(lo, hi, step),
    }
}

impl Plot {
    /// SVG text.
    pub fn svg(&self) -> String {
        register_font();
        let mut s = String::new();
        {
            let root = SVGBackend::with_string(&mut s, (self.w, self.h)).into_drawing_area();
            self.draw(&root).expect("SVG into a string");
            root.present().expect("SVG into a string");
        }
        s
    }

    /// PNG bytes of the same figure.
    pub fn png(&self) -> Vec<u8> {
        register_font();
        let mut rgb = vec![255u8; self.w as usize * self.h as usize * 3];
        {
            let root = BitMapBackend::with_buffer(&mut rgb, (self.w, self.h)).into_drawing_area();
            self.draw(&root).expect("drawing into memory");
            root.present().expect("drawing into memory");
        }
        // Fixed encoder settings: the bytes depend on the pixels only.
        let mut out = Vec::new();
        PngEncoder::new_with_quality(&mut out, CompressionType::Default, FilterType::Adaptive)
            .write_image(&rgb, self.w, self.h, image::ExtendedColorType::Rgb8)
            .expect("in-memory PNG");
        out
    }

    /// The legend column's width and the plotting area in figure pixels (left, top, right,
    /// bottom, exclusive), which ChartBuilder leaves after the margins and label areas.
    fn layout(&self) -> (u32, (u32, u32, u32, u32)) {
        register_font();
        let legend_w = match &self.kind {
            Kind::Lines { series, .. } => {
                let text = series
                    .iter()
                    .map(|s| font(LEGEND_PX).font.box_size(&s.name).map_or(0, |b| b.0))
                    .max()
                    .unwrap_or(0);
                text + (SWATCH + 3 * GAP) as u32
            }
            Kind::Bars { .. } => 0,
        };
        let left = MARGIN + Y_LABELS_W;
        let right = (self.w - legend_w).saturating_sub(MARGIN).max(left + 1);
        let top = TITLE_H + MARGIN;
        let bottom = self.h.saturating_sub(MARGIN + X_LABELS_H).max(top + 1);
        (legend_w, (left, top, right, bottom))
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        root.fill(&WHITE)?;
        let (legend_w, (left, top, right, bottom)) = self.layout();
        let (pw, ph) = ((right - left) as f64, (bottom - top) as f64);
        let (title, body) = root.split_vertically(TITLE_H);
        let (chart_area, legend_area) = body.split_horizontally(self.w - legend_w);
        title.draw(&Text::new(
            self.title.clone(),
            (((left + right) / 2) as i32, TITLE_H as i32 / 2 + 4),
            font(TITLE_PX).pos(Pos::new(HPos::Center, VPos::Center)),
        ))?;
        let mut builder = ChartBuilder::on(&chart_area);
        builder
            .margin(MARGIN)
            .x_label_area_size(X_LABELS_H)
            .y_label_area_size(Y_LABELS_W);
        match &self.kind {
            Kind::Lines {
                x,
                y,
                equal,
                xdesc,
                ydesc,
                series,
            } => {
                let (x, y, xstep, ystep) = if *equal {
                    // Equal metres per pixel on both axes, centred on the data; one tick step.
                    let scale = ((x.1 - x.0).max(1.0) / pw).max((y.1 - y.0).max(1.0) / ph) * 1.06;
                    let (cx, cy) = ((x.0 + x.1) / 2.0, (y.0 + y.1) / 2.0);
                    let (hw, hh) = (scale * pw / 2.0, scale * ph / 2.0);
                    let step = nice_step(2.0 * hw, pw / 90.0).max(nice_step(2.0 * hh, ph / 70.0));
                    ((cx - hw, cx + hw), (cy - hh, cy + hh), step, step)
                } else {
                    let xs = nice_step(x.1 - x.0, pw / 90.0);
                    let ys = nice_step(y.1 - y.0, ph / 60.0);
                    (*x, *y, xs, ys)
                };
                let (xd, yd) = (decimals(xstep), decimals(ystep));
                let mut chart =
                    builder.build_cartesian_2d(axis(x.0, x.1, xstep), axis(y.0, y.1, ystep))?;
                chart
                    .configure_mesh()
                    .x_desc(xdesc.as_str())
                    .y_desc(ydesc.as_str())
                    .label_style(font(TICK_PX))
                    .axis_desc_style(font(DESC_PX))
                    .x_label_formatter(&|v| label(*v, xd))
                    .y_label_formatter(&|v| label(*v, yd))
                    .bold_line_style(GRID)
                    .light_line_style(TRANSPARENT)
                    .axis_style(BLACK)
                    .draw()?;
                for s in series {
                    chart.draw_series(LineSeries::new(
                        s.pts.iter().copied(),
                        s.color.stroke_width(s.width),
                    ))?;
                }
                frame(chart.plotting_area())?;
                // The legend beside the plotting area, so it never covers data.
                for (k, s) in series.iter().enumerate() {
                    let yc = MARGIN as i32 + ROW / 2 + ROW * k as i32;
                    legend_area.draw(&PathElement::new(
                        vec![(GAP, yc), (GAP + SWATCH, yc)],
                        s.color.stroke_width(s.width.max(3)),
                    ))?;
                    legend_area.draw(&Text::new(
                        s.name.clone(),
                        (2 * GAP + SWATCH, yc),
                        font(LEGEND_PX).pos(Pos::new(HPos::Left, VPos::Center)),
                    ))?;
                }
            }
            Kind::Bars { ydesc, bars } => {
                // Room above the highest whisker for its value.
                let ymax = bars.iter().map(|b| b.mean + b.std).fold(1e-3f64, f64::max) * 1.25;
                let ystep = nice_step(ymax, ph / 60.0);
                let yd = decimals(ystep);
                let n = bars.len().max(1);
                // One label per bar at x = 0, 1, …
                let mut chart = builder
                    .build_cartesian_2d(axis(-0.5, n as f64 - 0.5, 1.0), axis(0.0, ymax, ystep))?;
                let name = |v: f64| {
                    bars.get(v.round().max(0.0) as usize)
                        .map(|b| b.name.clone())
                        .unwrap_or_default()
                };
                chart
                    .configure_mesh()
                    .disable_x_mesh()
                    .y_desc(ydesc.as_str())
                    .label_style(font(TICK_PX))
                    .axis_desc_style(font(DESC_PX))
                    .x_label_formatter(&|v| name(*v))
                    .y_label_formatter(&|v| label(*v, yd))
                    .bold_line_style(GRID)
                    .light_line_style(TRANSPARENT)
                    .axis_style(BLACK)
                    .draw()?;
                let ci = |i: usize| i as f64;
                chart.draw_series(bars.iter().enumerate().map(|(i, b)| {
                    Rectangle::new(
                        [(ci(i) - 0.3, 0.0), (ci(i) + 0.3, b.mean)],
                        b.color.filled(),
                    )
                }))?;
                let whisker = BLACK.stroke_width(2);
                for (i, b) in bars.iter().enumerate() {
                    let (lo, hi) = ((b.mean - b.std).max(0.0), b.mean + b.std);
                    chart.draw_series([
                        PathElement::new(vec![(ci(i), lo), (ci(i), hi)], whisker),
                        PathElement::new(vec![(ci(i) - 0.08, hi), (ci(i) + 0.08, hi)], whisker),
                        PathElement::new(vec![(ci(i) - 0.08, lo), (ci(i) + 0.08, lo)], whisker),
                    ])?;
                    // Two significant digits of the larger of mean and std.
                    let d = decimals(b.mean.abs().max(b.std).max(1e-9) / 10.0).min(4);
                    chart.draw_series(std::iter::once(
                        EmptyElement::at((ci(i), hi))
                            + Text::new(
                                format!("{} ± {}", label(b.mean, d), label(b.std, d)),
                                (0, -8),
                                font(VALUE_PX).pos(Pos::new(HPos::Center, VPos::Bottom)),
                            ),
                    ))?;
                }
                frame(chart.plotting_area())?;
            }
        }
        Ok(())
    }
}

/// A black box around the plotting area.
fn frame<DB: DrawingBackend, C: CoordTranslate>(
    area: &DrawingArea<DB, C>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (w, h) = area.dim_in_pixel();
    let area = area.strip_coord_spec();
    area.draw(&Rectangle::new(
        [(0, 0), (w as i32 - 1, h as i32 - 1)],
        ShapeStyle::from(&BLACK),
    ))
}

fn colors(n: usize) -> impl Iterator<Item = RGBColor> {
    (0..n).map(|k| COLORS[k % COLORS.len()])
}

/// The pair distance as a reader would say it (`Δ = 10 s`).
fn delta(rule: &PairRule) -> String {
    let v = format!("{:.3}", rule.delta);
    let v = v.trim_end_matches('0').trim_end_matches('.');
    format!("Δ = {v} {}", rule.unit.name())
}

/// Translational relative pose error of each method over time (pair end time since the start).
pub fn error_over_time(d: &DriveResult, rule: &PairRule) -> Plot {
    let tmax = d
        .methods
        .iter()
        .flat_map(|m| m.series.iter().map(|s| s.0))
        .fold(1.0f64, f64::max);
    let emax = d
        .methods
        .iter()
        .flat_map(|m| m.series.iter().map(|s| s.1))
        .fold(1e-3f64, f64::max);
    let series = d
        .methods
        .iter()
        .zip(colors(d.methods.len()))
        .map(|(m, color)| Series {
            name: m.method.clone(),
            color,
            width: 2,
            pts: m.series.iter().map(|s| (s.0, s.1)).collect(),
        })
        .collect();
    Plot {
        w: 1000,
        h: 480,
        title: format!("{}: relative pose error ({})", d.name, delta(rule)),
        kind: Kind::Lines {
            x: (0.0, tmax),
            y: (0.0, emax * 1.05),
            equal: false,
            xdesc: "time since start [s]".into(),
            ydesc: "translational error [m]".into(),
            series,
        },
    }
}

/// Ground truth and every method seen from above, equal scale on both axes.
pub fn top_view(d: &DriveResult) -> Plot {
    let all =
        d.gt.poses
            .iter()
            .chain(d.methods.iter().flat_map(|m| m.traj.poses.iter()));
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for p in all {
        x0 = x0.min(p.t[0]);
        x1 = x1.max(p.t[0]);
        y0 = y0.min(p.t[1]);
        y1 = y1.max(p.t[1]);
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (-1.0, 1.0, -1.0, 1.0);
    }
    // At most about 4000 points a line: enough for the figure, small SVG files.
    let thin = |t: &ugv_algo::traj::Trajectory| -> Vec<(f64, f64)> {
        t.poses
            .iter()
            .step_by((t.len() / 4000).max(1))
            .map(|q| (q.t[0], q.t[1]))
            .collect()
    };
    let mut series = vec![Series {
        name: "ground truth".into(),
        color: BLACK,
        width: 3,
        pts: thin(&d.gt),
    }];
    for (m, color) in d.methods.iter().zip(colors(d.methods.len())) {
        series.push(Series {
            name: m.method.clone(),
            color,
            width: 2,
            pts: thin(&m.traj),
        });
    }
    let mut plot = Plot {
        w: 900,
        h: 0,
        title: format!("{}: trajectories from above", d.name),
        kind: Kind::Lines {
            x: (x0, x1),
            y: (y0, y1),
            equal: true,
            xdesc: "x [m]".into(),
            ydesc: "y [m]".into(),
            series,
        },
    };
    // The figure's height follows the data's aspect ratio (within limits), so that equal
    // scale does not leave most of the plotting area empty.
    let (_, (l, _, r, _)) = plot.layout();
    let aspect = (y1 - y0).max(1.0) / (x1 - x0).max(1.0);
    let ph = ((r - l) as f64 * aspect).clamp(320.0, 800.0) as u32;
    plot.h = ph + TITLE_H + 2 * MARGIN + X_LABELS_H;
    plot
}

/// Translational RPE of each method as a bar (mean) with a ± std whisker, values written above.
pub fn rpe_summary(d: &DriveResult, rule: &PairRule) -> Plot {
    let bars = d
        .methods
        .iter()
        .zip(colors(d.methods.len()))
        .map(|(m, color)| Bar {
            name: m.method.clone(),
            color,
            mean: m.rpe.trans_m.mean,
            std: m.rpe.trans_m.std,
        })
        .collect();
    Plot {
        w: 200 + 150 * d.methods.len().max(2) as u32,
        h: 480,
        title: format!("{}: RPE mean ± std ({})", d.name, delta(rule)),
        kind: Kind::Bars {
            ydesc: "translational error [m]".into(),
            bars,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;
    use ugv_algo::traj::metrics::{DeltaUnit, Stats};
    use ugv_algo::traj::{Pose, Trajectory};

    use crate::stages::odometry::drive::MethodResult;
    use crate::stages::odometry::standalone::{ApeStats, RpeStats};

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(nice_step(10.0, 5.0), 2.0);
        assert_eq!(nice_step(0.6, 5.0), 0.2);
        assert_eq!(nice_step(0.5, 5.0), 0.1);
        assert_eq!(nice_step(37.0, 8.0), 5.0);
        assert_eq!(ticks(0.0, 10.0, 2.0), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        assert_eq!(ticks(-0.3, 0.3, 0.2), vec![-0.2, 0.0, 0.2]);
        let t = ticks(0.0, 0.3, 0.1);
        assert_eq!(t.len(), 4);
        assert_eq!(label(t[3], decimals(0.1)), "0.3");
        assert_eq!(label(-0.0001, 2), "0.00");
        assert_eq!(label(5.0, decimals(5.0)), "5");
        assert_eq!(label(-2.5, decimals(0.5)), "-2.5");
        let mut r = rule();
        assert_eq!(delta(&r), "Δ = 10 s");
        r.delta = 20.0 / 3.0;
        assert_eq!(delta(&r), "Δ = 6.667 s");
    }

    fn stats(mean: f64, std: f64) -> Stats {
        Stats {
            rmse: mean,
            mean,
            median: mean,
            std,
            min: 0.0,
            max: 2.0 * mean,
            n: 10,
        }
    }

    fn traj(f: impl Fn(f64) -> (f64, f64)) -> Trajectory {
        let stamps: Vec<f64> = (0..=600).map(|k| k as f64 * 0.1).collect();
        let poses = stamps
            .iter()
            .map(|t| {
                let (x, y) = f(*t);
                Pose {
                    t: [x, y, 0.0],
                    ..Pose::default()
                }
            })
            .collect();
        Trajectory {
            stamps,
            poses,
            quats_wxyz: None,
        }
    }

    /// A 60 s loop (a 20 m × 10 m ellipse) and three methods drifting away from it.
    fn drive() -> DriveResult {
        let loop_at = |t: f64, drift: f64| {
            let a = t / 60.0 * std::f64::consts::TAU;
            (10.0 * a.cos() + drift * t, 5.0 * a.sin() - 0.5 * drift * t)
        };
        let methods = [("wheel", 0.05f64), ("visual", -0.03), ("easf", 0.01)]
            .iter()
            .map(|(name, drift)| MethodResult {
                method: (*name).into(),
                matched: 601,
                rpe: RpeStats {
                    trans_m: stats(drift.abs() * 10.0, drift.abs() * 3.0),
                    rot_deg: stats(1.0, 0.1),
                },
                ape: ApeStats {
                    trans_m: stats(1.0, 0.1),
                },
                per_class: BTreeMap::new(),
                series: (100..=600)
                    .map(|k| {
                        let t = k as f64 * 0.1;
                        (t, drift.abs() * (10.0 + (t / 3.0).sin()), 1.0, None)
                    })
                    .collect(),
                traj: traj(|t| loop_at(t, *drift)),
                sensors: None,
            })
            .collect();
        DriveResult {
            name: "loop".into(),
            route: "loop".into(),
            t0: 0.0,
            duration_s: 0.0,
            distance_m: 0.0,
            gt: traj(|t| loop_at(t, 0.0)),
            class_seconds: BTreeMap::new(),
            methods,
            autolabels: Vec::new(),
            quality: None,
        }
    }

    fn rule() -> PairRule {
        PairRule {
            delta: 10.0,
            unit: DeltaUnit::Seconds,
            all_pairs: true,
            rel_tol: 0.1,
        }
    }

    fn decode(png: &[u8]) -> image::RgbImage {
        image::load_from_memory(png).unwrap().to_rgb8()
    }

    /// Pixels of `c` in the rectangle `[x0, x1) × [y0, y1)`.
    fn count(img: &image::RgbImage, (x0, y0, x1, y1): (u32, u32, u32, u32), c: RGBColor) -> usize {
        (y0..y1)
            .flat_map(|y| (x0..x1).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0 == [c.0, c.1, c.2])
            .count()
    }

    /// Pixels darker than light grey (text is antialiased, so not only pure black).
    fn dark(img: &image::RgbImage, (x0, y0, x1, y1): (u32, u32, u32, u32)) -> usize {
        (y0..y1)
            .flat_map(|y| (x0..x1).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|v| *v < 128))
            .count()
    }

    #[test]
    fn png_has_the_size_every_method_colour_and_text() {
        let d = drive();
        for (plot, methods_from) in [
            (error_over_time(&d, &rule()), 0),
            (top_view(&d), 1),
            (rpe_summary(&d, &rule()), 0),
        ] {
            let img = decode(&plot.png());
            assert_eq!(
                (img.width(), img.height()),
                (plot.w, plot.h),
                "{}",
                plot.title
            );
            let (w, h) = (plot.w, plot.h);
            let (_, (l, t, r, b)) = plot.layout();
            // Inside the frame and axes.
            let area = (l + 2, t + 2, r - 2, b - 2);
            let n = d.methods.len();
            for c in colors(n) {
                assert!(count(&img, area, c) > 50, "{}: {c:?}", plot.title);
            }
            if methods_from == 1 {
                assert!(count(&img, area, BLACK) > 500, "ground truth");
            }
            // Title, y-axis description (rotated, at the left edge) and x tick labels + description.
            assert!(
                dark(&img, (0, 0, w, TITLE_H)) > 200,
                "{}: title",
                plot.title
            );
            assert!(dark(&img, (0, t, MARGIN + 30, b)) > 150, "y desc");
            let below = (l, b + 4, r, h);
            assert!(dark(&img, below) > 300, "{}: x labels", plot.title);
        }
    }

    #[test]
    fn legend_is_beside_the_plot_with_every_name() {
        let d = drive();
        let plot = top_view(&d);
        let img = decode(&plot.png());
        let Kind::Lines { series, .. } = &plot.kind else {
            unreachable!()
        };
        // The legend column is right of the chart; each swatch in its colour, each name written.
        let (legend_w, _) = plot.layout();
        for (k, s) in series.iter().enumerate() {
            let yc = TITLE_H + MARGIN + (ROW / 2 + ROW * k as i32) as u32;
            let row = (plot.w - legend_w, yc - 10, plot.w, yc + 10);
            assert!(count(&img, row, s.color) >= 30, "swatch of {}", s.name);
            assert!(dark(&img, row) > 30, "name of {}", s.name);
        }
    }

    #[test]
    fn rendering_is_deterministic() {
        let d = drive();
        for plot in [
            error_over_time(&d, &rule()),
            top_view(&d),
            rpe_summary(&d, &rule()),
        ] {
            assert_eq!(plot.png(), plot.png());
            assert_eq!(plot.svg(), plot.svg());
        }
        // Another thread (fonts are registered once, process-wide) draws the same bytes.
        let here = top_view(&d).png();
        let there = std::thread::spawn(|| top_view(&drive()).png())
            .join()
            .unwrap();
        assert!(here == there);
    }

    #[test]
    fn svg_has_axis_labels_with_units_and_legend_names() {
        let d = drive();
        let svg = top_view(&d).svg();
        for s in [
            "\nx [m]\n",
            "\ny [m]\n",
            "\nground truth\n",
            "\nwheel\n",
            "\nvisual\n",
            "\neasf\n",
            "loop: trajectories from above",
            "font-family=\"DejaVu Sans, sans-serif\"",
            "<polyline",
            "stroke=\"#E69F00\"",
        ] {
            assert!(
                svg.to_ascii_lowercase().contains(&s.to_ascii_lowercase()),
                "{s} not in the SVG"
            );
        }
        let svg = error_over_time(&d, &rule()).svg();
        for s in [
            "time since start [s]",
            "translational error [m]",
            "relative pose error (Δ = 10 s)",
            "\neasf\n",
        ] {
            assert!(svg.contains(s), "{s} not in the SVG");
        }
        let svg = rpe_summary(&d, &rule()).svg();
        for s in ["translational error [m]", "\nwheel\n", "\n0.50 ± 0.15\n"] {
            assert!(svg.contains(s), "{s} not in the SVG");
        }
    }

    #[test]
    fn top_view_has_equal_scale() {
        let d = drive();
        let plot = top_view(&d);
        let svg = plot.svg();
        assert!(svg.starts_with("<svg"), "{}", &svg[..80]);
        // Ground truth spans 20 m in x and 10 m in y: its drawn box is twice as wide as tall.
        let img = decode(&plot.png());
        let (_, (l, t, r, b)) = plot.layout();
        let (mut x0, mut x1, mut y0, mut y1) = (u32::MAX, 0, u32::MAX, 0);
        for (x, y, p) in img.enumerate_pixels() {
            let inside = x > l + 1 && x + 2 < r && y > t + 1 && y + 2 < b;
            if inside && p.0 == [0, 0, 0] {
                (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
            }
        }
        let ratio = (x1 - x0) as f64 / (y1 - y0) as f64;
        assert!((ratio - 2.0).abs() < 0.05, "{ratio}");
    }
}
