//! Image resizing with Pillow's `BILINEAR` filter, bit for bit.
//!
//! Pillow's bilinear is a triangle filter whose support grows with the reduction factor (so a
//! 4× reduction averages every source pixel, it does not alias), applied as two separable
//! passes, horizontal then vertical, with 22-bit fixed-point weights. Matching it exactly
//! means a Python loader that resizes with `Image.resize(size, Image.BILINEAR)` sees the same
//! pixels as ugvdata's shards.

/// Fraction bits of the fixed-point weights (Pillow: `32 - 8 - 2`).
const PRECISION_BITS: u32 = 22;

/// Per-output-pixel source window (first index, length) and fixed-point weights.
struct Coeffs {
    ksize: usize,
    bounds: Vec<(usize, usize)>,
    weights: Vec<i32>,
}

fn triangle(x: f64) -> f64 {
    let x = x.abs();
    if x < 1.0 {
        1.0 - x
    } else {
        0.0
    }
}

/// Pillow's `precompute_coeffs` + `normalize_coeffs_8bpc` for a full-image box.
fn coeffs(in_size: usize, out_size: usize) -> Coeffs {
    let scale = in_size as f64 / out_size as f64;
    let filterscale = scale.max(1.0);
    let support = filterscale; // the triangle's support is 1
    let ksize = support.ceil() as usize * 2 + 1;
    let mut bounds = Vec::with_capacity(out_size);
    let mut weights = vec![0i32; out_size * ksize];
    let mut k = vec![0f64; ksize];
    for xx in 0..out_size {
        let center = (xx as f64 + 0.5) * scale;
        let ss = 1.0 / filterscale;
        // C's (int) truncates toward zero; negative starts clamp to 0 either way.
        let xmin = ((center - support + 0.5) as i64).max(0) as usize;
        let xmax = ((center + support + 0.5) as i64).min(in_size as i64) as usize;
        let n = xmax.saturating_sub(xmin);
        let mut ww = 0.0;
        for (x, kx) in k.iter_mut().enumerate().take(n) {
            let w = triangle((x as f64 + xmin as f64 - center + 0.5) * ss);
            *kx = w;
            ww += w;
        }
        for (x, kx) in k.iter().enumerate().take(n) {
            let v = if ww != 0.0 { kx / ww } else { *kx };
            let f = v * (1u32 << PRECISION_BITS) as f64;
            weights[xx * ksize + x] = if v < 0.0 {
                (-0.5 + f) as i32
            } else {
                (0.5 + f) as i32
            };
        }
        bounds.push((xmin, n));
    }
    Coeffs {
        ksize,
        bounds,
        weights,
    }
}

#[inline]
fn clip8(acc: i32) -> u8 {
    (acc >> PRECISION_BITS).clamp(0, 255) as u8
}

/// Resizes an interleaved 8-bit image (`channels` = 1–4, rows packed) from `w`×`h` to
/// `out_w`×`out_h`; equal to Pillow's `Image.resize((out_w, out_h), Image.BILINEAR)`.
pub fn resize_bilinear(
    src: &[u8],
    w: usize,
    h: usize,
    channels: usize,
    out_w: usize,
    out_h: usize,
) -> Vec<u8> {
    assert!(
        (1..=4).contains(&channels) && src.len() == w * h * channels,
        "image buffer does not match its size"
    );
    assert!(w > 0 && h > 0 && out_w > 0 && out_h > 0, "empty image");
    match channels {
        1 => resize_c::<1>(src, w, h, out_w, out_h),
        2 => resize_c::<2>(src, w, h, out_w, out_h),
        3 => resize_c::<3>(src, w, h, out_w, out_h),
        _ => resize_c::<4>(src, w, h, out_w, out_h),
    }
}

/// The resize for `C` channels: the channel loop unrolls and slices drop bounds checks.
fn resize_c<const C: usize>(src: &[u8], w: usize, h: usize, out_w: usize, out_h: usize) -> Vec<u8> {
    if (w, h) == (out_w, out_h) {
        return src.to_vec();
    }
    let half = 1i32 << (PRECISION_BITS - 1);
    let cv = coeffs(h, out_h);
    // Only the source rows the vertical pass reads are resampled horizontally.
    let y_first = cv.bounds[0].0;
    let y_last = cv.bounds[out_h - 1].0 + cv.bounds[out_h - 1].1;
    let (tmp, row0) = if w != out_w {
        let ch = coeffs(w, out_w);
        let rows = y_last - y_first;
        let mut tmp = vec![0u8; rows * out_w * C];
        for (y, out) in tmp.chunks_exact_mut(out_w * C).enumerate() {
            let line = &src[(y + y_first) * w * C..][..w * C];
            for (xx, (&(xmin, n), px)) in ch.bounds.iter().zip(out.chunks_exact_mut(C)).enumerate()
            {
                let k = &ch.weights[xx * ch.ksize..][..n];
                let window = &line[xmin * C..(xmin + n) * C];
                let mut acc = [half; C];
                for (s, &kx) in window.chunks_exact(C).zip(k) {
                    for c in 0..C {
                        acc[c] += s[c] as i32 * kx;
                    }
                }
                for c in 0..C {
                    px[c] = clip8(acc[c]);
                }
            }
        }
        (tmp, y_first)
    } else {
        (src.to_vec(), 0)
    };
    if h == out_h {
        return tmp;
    }
    let stride = out_w * C;
    let mut out = vec![0u8; stride * out_h];
    let mut acc = vec![0i32; stride];
    for (yy, (&(ymin, n), dst)) in cv
        .bounds
        .iter()
        .zip(out.chunks_exact_mut(stride))
        .enumerate()
    {
        let k = &cv.weights[yy * cv.ksize..][..n];
        acc.fill(half);
        // Row by row: each source row is read once, contiguously, per output row.
        for (y, &ky) in k.iter().enumerate() {
            let row = &tmp[(y + ymin - row0) * stride..][..stride];
            for (a, &v) in acc.iter_mut().zip(row) {
                *a += v as i32 * ky;
            }
        }
        for (d, &a) in dst.iter_mut().zip(&acc) {
            *d = clip8(a);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_image_stays_constant() {
        let src = vec![77u8; 640 * 480 * 3];
        let out = resize_bilinear(&src, 640, 480, 3, 160, 120);
        assert_eq!(out.len(), 160 * 120 * 3);
        assert!(out.iter().all(|&v| v == 77));
    }

    #[test]
    fn four_to_one_is_a_triangle_average() {
        // Reducing 8→2 pixels: support 4, each output averages 6 sources with triangle weights
        // (0.625, 0.875, 0.875, 0.625, 0.375, 0.125)/3.5. Pillow 13: Image.frombytes('L', (8, 1),
        // bytes(range(0, 80, 10))).resize((2, 1), Image.BILINEAR) → [19, 51].
        let src: Vec<u8> = (0..8).map(|i| i * 10).collect();
        let out = resize_bilinear(&src, 8, 1, 1, 2, 1);
        assert_eq!(out, vec![19, 51]);
    }

    /// sha256 of Pillow 13's `Image.fromarray(a, 'RGB').resize(size, Image.BILINEAR)` of the
    /// 640×480 pattern `a[y, x, c] = (7x + 13y + 101c + (x·y mod 31)) mod 256`.
    #[test]
    fn equals_pillow_bit_for_bit() {
        use sha2::{Digest, Sha256};
        let (w, h) = (640usize, 480usize);
        let mut src = Vec::with_capacity(w * h * 3);
        for y in 0..h {
            for x in 0..w {
                for c in 0..3 {
                    src.push(((x * 7 + y * 13 + c * 101 + (x * y) % 31) % 256) as u8);
                }
            }
        }
        for ((ow, oh), want) in [
            (
                (160, 120),
                "24ce7d39780746daef8d6ca17cda1005262ef944fac8fbafaf4a4fe519e4efce",
            ),
            (
                (224, 224),
                "fda2c3e461ce0b060b784365d57a94883be53fe01684898a4371cc8f45579da3",
            ),
            (
                (700, 500),
                "b4c7130e3fb73416494e072a1fbe3b2ecc356da6931f35cbf07092135c748ec1",
            ),
            (
                (33, 17),
                "28ee50c971af3fa0c3e563f878953f2fb3034506b542b22cd5848d8495274908",
            ),
        ] {
            let out = resize_bilinear(&src, w, h, 3, ow, oh);
            let got: String = Sha256::digest(&out)
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect();
            assert_eq!(got, want, "{ow}×{oh}");
        }
    }

    #[test]
    fn identity_size_copies() {
        let src: Vec<u8> = (0..48).collect();
        assert_eq!(resize_bilinear(&src, 4, 4, 3, 4, 4), src);
    }
}
