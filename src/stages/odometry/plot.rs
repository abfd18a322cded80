//! evaluate-odometry's figures: trajectories seen from above (equal scale on both axes),
//! translational relative pose error over time, and its mean ± std per method. Drawing is
//! [`crate::output::figure`]'s.

use plotters::style::BLACK;
use ugv_algo::traj::metrics::PairRule;

use super::drive::DriveResult;
pub use crate::output::figure::Plot;
use crate::output::figure::{colors, Bar, Kind, Series, MARGIN, TITLE_H, X_LABELS_H};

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

    use crate::output::figure::ROW;
    use crate::stages::odometry::drive::MethodResult;
    use crate::stages::odometry::standalone::{ApeStats, RpeStats};
    use plotters::style::RGBColor;

    #[test]
    fn the_pair_distance_reads_as_written() {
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
            classifier: None,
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
