//! JPEG for ugvdata, one code path on every machine: libjpeg-turbo's code as mozjpeg ships
//! it, compiled from vendored C by `mozjpeg-sys` (a C compiler is all a build needs; no
//! system library, no nasm, no SIMD dispatch, so the same bytes and pixels everywhere).
//!
//! - Decoding at reduced scale in the DCT domain (build-dataset's `jpeg_scaling = "dct"`):
//!   the TurboJPEG API with the defaults Pillow's `Image.draft` uses (islow IDCT, fancy
//!   upsampling), so the pixels are the ones a Python user gets from Pillow (equal on 320
//!   camera frames at 1/2 and 1/4: docs/performance.md).
//! - Encoding (the simulator's camera): the libjpeg API with mozjpeg's `JCP_FASTEST`
//!   profile and tjCompress2's settings, i.e. libjpeg-turbo's baseline 4:2:0 JFIF, byte for
//!   byte what libjpeg-turbo's `tjCompress2` writes. mozjpeg's own default profile
//!   (progressive, trellis) is 12x slower and is never used.

mod decode;
mod encode;

pub use decode::decode_draft;
pub use encode::encode_jpeg;

/// The JPEG library every build uses (recorded in simulate.json and a dataset's manifest).
pub const LIBRARY: &str = "mozjpeg 4.1.5 (libjpeg-turbo 2.1 code, portable C, mozjpeg-sys 2.2.3)";

/// Which encoder the simulator's camera uses (recorded in simulate.json).
pub const ENCODER: &str = LIBRARY;

/// Pillow's `Image.draft` rule: the largest reduction 1/s, s ∈ {8, 4, 2, 1}, with
/// `s <= min(width / min_width, height / min_height)` (integer division), so the decoded
/// frame is never smaller than the size it will be resized to.
pub fn draft_scale(width: u32, height: u32, min_width: u32, min_height: u32) -> u32 {
    let s = (width / min_width.max(1)).min(height / min_height.max(1));
    [8, 4, 2, 1].into_iter().find(|&c| s >= c).unwrap_or(1)
}

/// A decoded frame: `height × width × 3` RGB8.
#[derive(Debug, Clone, PartialEq)]
pub struct Rgb {
    /// Pixels per row.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Interleaved RGB8, rows top to bottom.
    pub pixels: Vec<u8>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encodes_a_decodable_baseline_jpeg() {
        let (w, h) = (64u32, 48u32);
        let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i % 251) as u8).collect();
        let mut out = Vec::new();
        encode_jpeg(&rgb, w, h, 80, &mut out).unwrap();
        assert_eq!(&out[..2], &[0xFF, 0xD8]);
        assert_eq!(&out[out.len() - 2..], &[0xFF, 0xD9]);
        // SOF0 (baseline) with the frame size.
        let sof = out
            .windows(2)
            .position(|w| w == [0xFF, 0xC0])
            .expect("baseline SOF0");
        assert_eq!(u16::from_be_bytes([out[sof + 5], out[sof + 6]]), h as u16);
        assert_eq!(u16::from_be_bytes([out[sof + 7], out[sof + 8]]), w as u16);
        assert!(encode_jpeg(&rgb[1..], w, h, 80, &mut out).is_err());
        // An error inside libjpeg (here: an empty image) comes back as an Err, not an abort.
        let err = encode_jpeg(&[], 0, 0, 80, &mut out).unwrap_err();
        assert!(err.contains("JPEG"), "{err}");
    }

    #[test]
    fn draft_scale_is_pillows_rule() {
        assert_eq!(draft_scale(640, 480, 160, 120), 4);
        assert_eq!(draft_scale(640, 480, 224, 224), 2);
        assert_eq!(draft_scale(640, 480, 161, 120), 2);
        assert_eq!(draft_scale(640, 480, 80, 60), 8);
        assert_eq!(draft_scale(640, 480, 20, 10), 8);
        assert_eq!(draft_scale(640, 480, 640, 480), 1);
        assert_eq!(draft_scale(100, 100, 200, 200), 1);
        assert_eq!(draft_scale(100, 100, 0, 0), 8);
    }

    #[test]
    fn decodes_at_reduced_scale() {
        // A smooth 64×48 gradient survives a 1/4-scale decode within a few levels of the
        // 4×4 block means.
        let (w, h) = (64u32, 48u32);
        let rgb: Vec<u8> = (0..h)
            .flat_map(|y| (0..w).flat_map(move |x| [(x * 4) as u8, (y * 5) as u8, 128]))
            .collect();
        let mut jpg = Vec::new();
        encode_jpeg(&rgb, w, h, 95, &mut jpg).unwrap();
        let d = decode_draft(&jpg, 16, 12).unwrap();
        assert_eq!((d.width, d.height, d.pixels.len()), (16, 12, 16 * 12 * 3));
        for by in 0..12usize {
            for bx in 0..16usize {
                for c in 0..3 {
                    let mut sum = 0u32;
                    for y in 0..4 {
                        for x in 0..4 {
                            sum += rgb[((by * 4 + y) * w as usize + bx * 4 + x) * 3 + c] as u32;
                        }
                    }
                    let mean = sum as f64 / 16.0;
                    let got = d.pixels[(by * 16 + bx) * 3 + c] as f64;
                    assert!(
                        (got - mean).abs() <= 6.0,
                        "({bx},{by}) c{c}: {got} vs {mean}"
                    );
                }
            }
        }
        // 13×11 keeps 1/4 (64/13 = 4, 48/11 = 4): ⌈64/4⌉ × ⌈48/4⌉.
        assert_eq!(decode_draft(&jpg, 13, 11).unwrap().width, 16);
        // Cut in the headers, and cut in the entropy-coded data: both errors, never a
        // frame padded with grey.
        let err = decode_draft(&jpg[..jpg.len() / 2], 16, 12).unwrap_err();
        assert!(err.starts_with("JPEG: "), "{err}");
        let err = decode_draft(&jpg[..jpg.len() - 16], 16, 12).unwrap_err();
        assert!(err.contains("Premature end"), "{err}");
        assert!(decode_draft(b"not a jpeg", 16, 12).is_err());
        // Regression: after a failed decode the thread's next frame decodes whole (the
        // failed handle once answered the next header with a 0×0 frame).
        assert_eq!(decode_draft(&jpg, 16, 12).unwrap(), d);
        assert!(decode_draft(b"not a jpeg", 16, 12).is_err());
    }
}
