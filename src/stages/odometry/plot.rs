//! Report plots as a small list of primitives (polylines, rectangles, text) rendered to SVG
//! and to PNG with a built-in 3×5 pixel font, so figures need no plotting library.

use std::fmt::Write as _;

use super::drive::DriveResult;

/// Method colours (colour-blind friendly, Okabe–Ito), in method order; ground truth is black.
const COLORS: [[u8; 3]; 7] = [
    [230, 159, 0],
    [86, 180, 233],
    [0, 158, 115],
    [213, 94, 0],
    [204, 121, 167],
    [0, 114, 178],
    [240, 228, 66],
];
const BLACK: [u8; 3] = [0, 0, 0];
const GREY: [u8; 3] = [200, 200, 200];

enum Item {
    Line {
        pts: Vec<(f64, f64)>,
        color: [u8; 3],
        width: f64,
    },
    Rect {
        x: f64,
        y: f64,
        w: f64,
        h: f64,
        color: [u8; 3],
    },
    Text {
        x: f64,
        y: f64,
        s: String,
        end: bool,
    },
}

/// A figure in pixel coordinates.
pub struct Plot {
    w: u32,
    h: u32,
    items: Vec<Item>,
}

const MARGIN_L: f64 = 70.0;
const MARGIN_R: f64 = 150.0;
const MARGIN_T: f64 = 30.0;
const MARGIN_B: f64 = 45.0;

/// Data → pixel mapping of a plot area.
struct Axes {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    w: f64,
    h: f64,
}

impl Axes {
    fn px(&self, x: f64, y: f64) -> (f64, f64) {
        (
            MARGIN_L + (x - self.x0) / (self.x1 - self.x0) * self.w,
            MARGIN_T + (1.0 - (y - self.y0) / (self.y1 - self.y0)) * self.h,
        )
    }
}

/// Round tick positions covering `[a, b]`.
fn ticks(a: f64, b: f64) -> Vec<f64> {
    let span = (b - a).max(1e-9);
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let mut t = (a / step).ceil() * step;
    let mut out = Vec::new();
    while t <= b + 1e-9 * span {
        out.push(if t.abs() < step * 1e-9 { 0.0 } else { t });
        t += step;
    }
    out
}

fn label(v: f64) -> String {
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.into()
    }
}

impl Plot {
    fn frame(w: u32, h: u32, ax: &Axes, title: &str, xlabel: &str, ylabel: &str) -> Plot {
        let mut p = Plot {
            w,
            h,
            items: Vec::new(),
        };
        for t in ticks(ax.x0, ax.x1) {
            let (x, _) = ax.px(t, ax.y0);
            p.items.push(Item::Line {
                pts: vec![(x, MARGIN_T), (x, MARGIN_T + ax.h)],
                color: GREY,
                width: 1.0,
            });
            p.items.push(Item::Text {
                x,
                y: MARGIN_T + ax.h + 16.0,
                s: label(t),
                end: false,
            });
        }
        for t in ticks(ax.y0, ax.y1) {
            let (_, y) = ax.px(ax.x0, t);
            p.items.push(Item::Line {
                pts: vec![(MARGIN_L, y), (MARGIN_L + ax.w, y)],
                color: GREY,
                width: 1.0,
            });
            p.items.push(Item::Text {
                x: MARGIN_L - 6.0,
                y: y + 4.0,
                s: label(t),
                end: true,
            });
        }
        let (l, r, t, b) = (MARGIN_L, MARGIN_L + ax.w, MARGIN_T, MARGIN_T + ax.h);
        p.items.push(Item::Line {
            pts: vec![(l, t), (r, t), (r, b), (l, b), (l, t)],
            color: BLACK,
            width: 1.0,
        });
        p.items.push(Item::Text {
            x: l,
            y: 18.0,
            s: title.into(),
            end: false,
        });
        p.items.push(Item::Text {
            x: r,
            y: b + 36.0,
            s: xlabel.into(),
            end: true,
        });
        p.items.push(Item::Text {
            x: l,
            y: t - 4.0 + 0.0 * b,
            s: String::new(),
            end: false,
        });
        p.items.push(Item::Text {
            x: 8.0,
            y: t + ax.h / 2.0,
            s: ylabel.into(),
            end: false,
        });
        p
    }

    fn legend(&mut self, names: &[(String, [u8; 3])], ax: &Axes) {
        for (k, (n, c)) in names.iter().enumerate() {
            let y = MARGIN_T + 10.0 + 20.0 * k as f64;
            let x = MARGIN_L + ax.w + 12.0;
            self.items.push(Item::Rect {
                x,
                y: y - 6.0,
                w: 14.0,
                h: 8.0,
                color: *c,
            });
            self.items.push(Item::Text {
                x: x + 20.0,
                y: y + 2.0,
                s: n.clone(),
                end: false,
            });
        }
    }

    /// SVG text.
    pub fn svg(&self) -> String {
        let mut s = format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"{}\" viewBox=\"0 0 {} {}\" font-family=\"sans-serif\" font-size=\"11\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n",
            self.w, self.h, self.w, self.h
        );
        let hex = |c: [u8; 3]| format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2]);
        for it in &self.items {
            match it {
                Item::Line { pts, color, width } => {
                    let mut d = String::new();
                    for (x, y) in pts {
                        let _ = write!(d, "{x:.1},{y:.1} ");
                    }
                    let _ = writeln!(s, "<polyline fill=\"none\" stroke=\"{}\" stroke-width=\"{width}\" points=\"{}\"/>", hex(*color), d.trim_end());
                }
                Item::Rect { x, y, w, h, color } => {
                    let _ = writeln!(s, "<rect x=\"{x:.1}\" y=\"{y:.1}\" width=\"{w:.1}\" height=\"{h:.1}\" fill=\"{}\"/>", hex(*color));
                }
                Item::Text { x, y, s: t, end } if !t.is_empty() => {
                    let esc = t
                        .replace('&', "&amp;")
                        .replace('<', "&lt;")
                        .replace('>', "&gt;");
                    let anchor = if *end { " text-anchor=\"end\"" } else { "" };
                    let _ = writeln!(s, "<text x=\"{x:.1}\" y=\"{y:.1}\"{anchor}>{esc}</text>");
                }
                Item::Text { .. } => {}
            }
        }
        s + "</svg>\n"
    }

    /// PNG bytes of the same figure.
    pub fn png(&self) -> Vec<u8> {
        let mut img = image::RgbImage::from_pixel(self.w, self.h, image::Rgb([255, 255, 255]));
        // Pixels outside the image are dropped (lines and text may run past the frame).
        let put = |img: &mut image::RgbImage, px: i64, py: i64, c: [u8; 3]| {
            if px >= 0 && py >= 0 && (px as u32) < img.width() && (py as u32) < img.height() {
                img.put_pixel(px as u32, py as u32, image::Rgb(c));
            }
        };
        let dot = |img: &mut image::RgbImage, x: f64, y: f64, r: f64, c: [u8; 3]| {
            let (x0, x1) = ((x - r).floor() as i64, (x + r).ceil() as i64);
            let (y0, y1) = ((y - r).floor() as i64, (y + r).ceil() as i64);
            for py in y0..=y1 {
                for px in x0..=x1 {
                    let (dx, dy) = (px as f64 - x, py as f64 - y);
                    if dx * dx + dy * dy <= r * r + 0.25 {
                        put(img, px, py, c);
                    }
                }
            }
        };
        for it in &self.items {
            match it {
                Item::Line { pts, color, width } => {
                    for w in pts.windows(2) {
                        let ((ax, ay), (bx, by)) = (w[0], w[1]);
                        let n = ((bx - ax).hypot(by - ay) * 2.0).ceil().max(1.0) as usize;
                        for k in 0..=n {
                            let f = k as f64 / n as f64;
                            dot(
                                &mut img,
                                ax + f * (bx - ax),
                                ay + f * (by - ay),
                                width / 2.0,
                                *color,
                            );
                        }
                    }
                }
                Item::Rect { x, y, w, h, color } => {
                    for py in (*y as i64)..((y + h) as i64) {
                        for px in (*x as i64)..((x + w) as i64) {
                            put(&mut img, px, py, *color);
                        }
                    }
                }
                Item::Text { x, y, s, end } => {
                    let scale = 2i64;
                    let width = s.chars().count() as i64 * 4 * scale;
                    let left = if *end { *x as i64 - width } else { *x as i64 };
                    let top = *y as i64 - 5 * scale;
                    for (k, ch) in s.chars().enumerate() {
                        let g = glyph(ch);
                        for (row, bits) in g.iter().enumerate() {
                            for col in 0..3 {
                                if bits >> (2 - col) & 1 == 1 {
                                    for sy in 0..scale {
                                        for sx in 0..scale {
                                            let px = left + (k as i64 * 4 + col) * scale + sx;
                                            let py = top + row as i64 * scale + sy;
                                            put(&mut img, px, py, BLACK);
                                        }
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
        let mut out = Vec::new();
        image::codecs::png::PngEncoder::new(&mut out)
            .write_image(img.as_raw(), self.w, self.h, image::ExtendedColorType::Rgb8)
            .expect("in-memory PNG");
        out
    }
}

use image::ImageEncoder as _;

/// Rows of a 3×5 glyph (bit 2 = left column); lower case is drawn as upper case.
fn glyph(c: char) -> [u8; 5] {
    match c.to_ascii_uppercase() {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        ',' => [0, 0, 0, 2, 4],
        '-' => [0, 0, 7, 0, 0],
        '_' => [0, 0, 0, 0, 7],
        '+' => [0, 2, 7, 2, 0],
        '±' => [2, 7, 2, 0, 7],
        '(' => [1, 2, 2, 2, 1],
        ')' => [4, 2, 2, 2, 4],
        '/' => [1, 1, 2, 4, 4],
        ':' => [0, 2, 0, 2, 0],
        '%' => [5, 1, 2, 4, 5],
        '=' => [0, 7, 0, 7, 0],
        'A' => [2, 5, 7, 5, 5],
        'B' => [6, 5, 6, 5, 6],
        'C' => [3, 4, 4, 4, 3],
        'D' => [6, 5, 5, 5, 6],
        'E' => [7, 4, 6, 4, 7],
        'F' => [7, 4, 6, 4, 4],
        'G' => [3, 4, 5, 5, 3],
        'H' => [5, 5, 7, 5, 5],
        'I' => [7, 2, 2, 2, 7],
        'J' => [1, 1, 1, 5, 2],
        'K' => [5, 5, 6, 5, 5],
        'L' => [4, 4, 4, 4, 7],
        'M' => [5, 7, 7, 5, 5],
        'N' => [6, 5, 5, 5, 5],
        'O' => [2, 5, 5, 5, 2],
        'P' => [6, 5, 6, 4, 4],
        'Q' => [2, 5, 5, 6, 3],
        'R' => [6, 5, 6, 5, 5],
        'S' => [3, 4, 2, 1, 6],
        'T' => [7, 2, 2, 2, 2],
        'U' => [5, 5, 5, 5, 7],
        'V' => [5, 5, 5, 5, 2],
        'W' => [5, 5, 7, 7, 5],
        'X' => [5, 5, 2, 5, 5],
        'Y' => [5, 5, 2, 2, 2],
        'Z' => [7, 1, 2, 4, 7],
        _ => [0, 0, 0, 0, 0],
    }
}

fn colors(n: usize) -> impl Iterator<Item = [u8; 3]> {
    (0..n).map(|k| COLORS[k % COLORS.len()])
}

/// Relative translation error of each method over time (pair end time since the start).
pub fn error_over_time(d: &DriveResult) -> Plot {
    let (w, h) = (900u32, 420u32);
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
    let ax = Axes {
        x0: 0.0,
        x1: tmax,
        y0: 0.0,
        y1: emax * 1.05,
        w: w as f64 - MARGIN_L - MARGIN_R,
        h: h as f64 - MARGIN_T - MARGIN_B,
    };
    let mut p = Plot::frame(
        w,
        h,
        &ax,
        &format!("{}: relative error over time", d.name),
        "time (s)",
        "m",
    );
    let mut names = Vec::new();
    for (m, c) in d.methods.iter().zip(colors(d.methods.len())) {
        let pts = m.series.iter().map(|s| ax.px(s.0, s.1)).collect();
        p.items.push(Item::Line {
            pts,
            color: c,
            width: 1.5,
        });
        names.push((m.method.clone(), c));
    }
    p.legend(&names, &ax);
    p
}

/// Ground truth and every method seen from above, equal scale on both axes.
pub fn top_view(d: &DriveResult) -> Plot {
    let (w, h) = (800u32, 700u32);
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
    let (aw, ah) = (
        w as f64 - MARGIN_L - MARGIN_R,
        h as f64 - MARGIN_T - MARGIN_B,
    );
    // Equal metres per pixel on both axes, centred.
    let scale = ((x1 - x0).max(1.0) / aw).max((y1 - y0).max(1.0) / ah) * 1.05;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let ax = Axes {
        x0: cx - scale * aw / 2.0,
        x1: cx + scale * aw / 2.0,
        y0: cy - scale * ah / 2.0,
        y1: cy + scale * ah / 2.0,
        w: aw,
        h: ah,
    };
    let mut p = Plot::frame(
        w,
        h,
        &ax,
        &format!("{}: trajectories from above", d.name),
        "x (m)",
        "y",
    );
    let mut names = vec![("ground truth".to_string(), BLACK)];
    let step = |n: usize| (n / 4000).max(1);
    let pts =
        d.gt.poses
            .iter()
            .step_by(step(d.gt.len()))
            .map(|q| ax.px(q.t[0], q.t[1]))
            .collect();
    p.items.push(Item::Line {
        pts,
        color: BLACK,
        width: 2.0,
    });
    for (m, c) in d.methods.iter().zip(colors(d.methods.len())) {
        let pts = m
            .traj
            .poses
            .iter()
            .step_by(step(m.traj.len()))
            .map(|q| ax.px(q.t[0], q.t[1]))
            .collect();
        p.items.push(Item::Line {
            pts,
            color: c,
            width: 1.2,
        });
        names.push((m.method.clone(), c));
    }
    p.legend(&names, &ax);
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(ticks(0.0, 10.0), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        assert_eq!(ticks(-0.3, 0.3), vec![-0.2, 0.0, 0.2]);
        assert_eq!(ticks(0.0, 0.3), vec![0.0, 0.1, 0.2, 0.30000000000000004]);
        assert_eq!(label(0.30000000000000004), "0.3");
    }

    #[test]
    fn svg_and_png_render_the_same_items() {
        let ax = Axes {
            x0: 0.0,
            x1: 1.0,
            y0: 0.0,
            y1: 1.0,
            w: 100.0,
            h: 100.0,
        };
        let mut p = Plot::frame(320, 200, &ax, "T<1>", "x", "y");
        p.items.push(Item::Line {
            pts: vec![ax.px(0.0, 0.0), ax.px(1.0, 1.0)],
            color: COLORS[0],
            width: 2.0,
        });
        let svg = p.svg();
        assert!(svg.contains("T&lt;1&gt;") && svg.contains("stroke=\"#e69f00\""));
        let png = p.png();
        let img = image::load_from_memory(&png).unwrap().to_rgb8();
        assert_eq!((img.width(), img.height()), (320, 200));
        // The diagonal passes through the centre of the axes in the method colour.
        let (cx, cy) = ax.px(0.5, 0.5);
        assert_eq!(img.get_pixel(cx as u32, cy as u32).0, COLORS[0]);
    }
}
