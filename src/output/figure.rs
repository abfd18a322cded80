//! Report figures drawn with `plotters`: line charts (time series, or equal-scale views from
//! above) and bar charts of mean ± std. The stages make the figures (evaluate-odometry's
//! trajectories and errors, evaluate-steering's commands over time) from these.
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

/// DejaVu Sans 2.37 (see `assets/fonts/README.md`).
const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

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
pub(crate) const TITLE_H: u32 = 40;
pub(crate) const MARGIN: u32 = 12;
pub(crate) const X_LABELS_H: u32 = 62;
const Y_LABELS_W: u32 = 90;
/// Legend: swatch length, gaps, row height.
const SWATCH: i32 = 30;
const GAP: i32 = 10;
pub(crate) const ROW: i32 = 30;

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
pub(crate) struct Series {
    pub(crate) name: String,
    pub(crate) color: RGBColor,
    pub(crate) width: u32,
    pub(crate) pts: Vec<(f64, f64)>,
}

/// One bar of a bar chart: mean ± std.
pub(crate) struct Bar {
    pub(crate) name: String,
    pub(crate) color: RGBColor,
    pub(crate) mean: f64,
    pub(crate) std: f64,
}

pub(crate) enum Kind {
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
    pub(crate) w: u32,
    pub(crate) h: u32,
    pub(crate) title: String,
    pub(crate) kind: Kind,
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
    pub(crate) fn layout(&self) -> (u32, (u32, u32, u32, u32)) {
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

pub(crate) fn colors(n: usize) -> impl Iterator<Item = RGBColor> {
    (0..n).map(|k| COLORS[k % COLORS.len()])
}

#[cfg(test)]
mod tests {
    use super::*;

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
    }
}
