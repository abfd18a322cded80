//! Camera frames of a drive store: a time index for alignment, and decoding + resizing of
//! only the frames a stage uses (build-dataset's samples, the scene classifier's frames).

use ugv_algo::resize::resize_bilinear;

use super::DataError;
use crate::config::dataset::{JpegScaling, StreamClock};
use crate::store::blob::BlobRef;
use crate::store::kind::Kind;
use crate::store::manifest::Stream;
use crate::store::reader::Drive;

/// How a frame's bytes are laid out.
#[derive(Debug, Clone, PartialEq)]
pub enum FrameKind {
    /// JPEG or PNG (CompressedImage); `format` as the message gives it.
    Compressed,
    /// Raw pixels (Image).
    Raw {
        /// Pixels per row.
        width: u32,
        /// Rows.
        height: u32,
        /// ROS encoding (rgb8, bgr8, mono8, rgba8, bgra8, bayer_*8).
        encoding: String,
        /// Bytes per row.
        step: u32,
    },
}

/// The frames of a camera stream, sorted by time.
pub struct CameraIndex {
    /// Frame times on the configured clock, ascending.
    pub times: Vec<i64>,
    /// Row of the table of each sorted frame.
    pub rows: Vec<u32>,
    /// Blob of each sorted frame.
    pub blobs: Vec<BlobRef>,
    /// The distinct frame layouts (one for almost every camera).
    layouts: Vec<FrameKind>,
    /// Index into `layouts` of each sorted frame.
    layout: Vec<u16>,
    /// After [`CameraIndex::keep_only`]: each kept frame's position among all sorted frames.
    kept: Option<Vec<u32>>,
    /// Frames of the stream.
    total: usize,
}

impl CameraIndex {
    /// Reads the index columns of a camera stream.
    pub fn load(drive: &Drive, stream: &Stream, clock: StreamClock) -> Result<Self, DataError> {
        let raw = match stream.kind {
            Kind::CompressedImage => false,
            Kind::Image => true,
            k => {
                return Err(DataError::Drive {
                    path: drive.dir.clone(),
                    detail: format!(
                        "camera stream `{}` holds {k} rows; expected Image or CompressedImage",
                        stream.topic
                    ),
                })
            }
        };
        let mut cols = vec![
            "log_time_ns",
            "header_stamp_ns",
            "blob_chunk",
            "blob_offset",
            "blob_len",
        ];
        if raw {
            cols.extend(["width", "height", "encoding", "step"]);
        }
        let f = drive.read_columns(stream, &cols)?;
        let t = f.times(clock == StreamClock::Header)?;
        let refs = f.blob_refs()?;
        let kinds: Vec<FrameKind> = if raw {
            let (w, h, e, s) = (
                f.u32("width")?,
                f.u32("height")?,
                f.str("encoding")?,
                f.u32("step")?,
            );
            (0..t.len())
                .map(|i| FrameKind::Raw {
                    width: w[i],
                    height: h[i],
                    encoding: e[i].clone(),
                    step: s[i],
                })
                .collect()
        } else {
            vec![FrameKind::Compressed; t.len()]
        };
        let mut order: Vec<usize> = (0..t.len()).collect();
        order.sort_by_key(|&i| t[i]);
        let mut layouts: Vec<FrameKind> = Vec::new();
        let mut layout = Vec::with_capacity(order.len());
        for &i in &order {
            let k = match layouts.iter().position(|l| *l == kinds[i]) {
                Some(k) => k,
                None if layouts.len() < u16::MAX as usize => {
                    layouts.push(kinds[i].clone());
                    layouts.len() - 1
                }
                None => {
                    return Err(DataError::Drive {
                        path: drive.dir.clone(),
                        detail: format!(
                            "camera stream `{}` changes its image layout more than 65,535 times",
                            stream.topic
                        ),
                    })
                }
            };
            layout.push(k as u16);
        }
        Ok(CameraIndex {
            times: order.iter().map(|&i| t[i]).collect(),
            rows: order.iter().map(|&i| i as u32).collect(),
            blobs: order.iter().map(|&i| refs[i]).collect(),
            layouts,
            layout,
            kept: None,
            total: order.len(),
        })
    }

    /// Frames of the stream (also after [`CameraIndex::keep_only`]).
    pub fn total(&self) -> usize {
        self.total
    }

    /// Position of frame `i` among all of the stream's frames sorted by time.
    pub fn frame(&self, i: usize) -> usize {
        self.kept.as_ref().map_or(i, |k| k[i] as usize)
    }

    /// Keeps only the frames at sorted positions `used` (ascending, distinct): the write pass
    /// needs the frames samples use, not a drive's every frame (a third of them at 30 Hz
    /// camera / 10 Hz LiDAR), so the index no longer grows with the drive's frame count.
    /// Frame `used[j]` becomes frame `j`.
    pub fn keep_only(&mut self, used: &[usize]) {
        debug_assert!(used.windows(2).all(|w| w[0] < w[1]));
        self.times = used.iter().map(|&i| self.times[i]).collect();
        self.rows = used.iter().map(|&i| self.rows[i]).collect();
        self.blobs = used.iter().map(|&i| self.blobs[i]).collect();
        self.layout = used.iter().map(|&i| self.layout[i]).collect();
        self.kept = Some(used.iter().map(|&i| self.frame(i) as u32).collect());
    }

    /// The layout of sorted frame `i`.
    pub fn kind(&self, i: usize) -> &FrameKind {
        &self.layouts[self.layout[i] as usize]
    }
}

/// Decodes a frame to interleaved RGB8 (width, height, pixels).
pub fn decode_rgb(bytes: &[u8], kind: &FrameKind) -> Result<(usize, usize, Vec<u8>), String> {
    match kind {
        FrameKind::Compressed => {
            let img = image::load_from_memory(bytes).map_err(|e| format!("image decode: {e}"))?;
            let rgb = img.to_rgb8();
            let (w, h) = rgb.dimensions();
            Ok((w as usize, h as usize, rgb.into_raw()))
        }
        FrameKind::Raw {
            width,
            height,
            encoding,
            step,
        } => {
            let (w, h, step) = (*width as usize, *height as usize, *step as usize);
            let bpp = match encoding.as_str() {
                "rgb8" | "bgr8" => 3,
                "rgba8" | "bgra8" => 4,
                "mono8" | "8UC1" => 1,
                e if e.starts_with("bayer_") && e.ends_with('8') => 1,
                e => return Err(format!("raw image encoding `{e}` is not supported (rgb8, bgr8, rgba8, bgra8, mono8, bayer_*8)")),
            };
            if w == 0 || h == 0 || step < w * bpp || bytes.len() < step * (h - 1) + w * bpp {
                return Err(format!(
                    "raw image {w}×{h} {encoding} step {step}: {} bytes is too short",
                    bytes.len()
                ));
            }
            if let Some(pattern) = encoding.strip_prefix("bayer_") {
                return debayer(bytes, w, h, step, &pattern[..4]);
            }
            let mut out = Vec::with_capacity(w * h * 3);
            for y in 0..h {
                let row = &bytes[y * step..y * step + w * bpp];
                for px in row.chunks_exact(bpp) {
                    match encoding.as_str() {
                        "rgb8" | "rgba8" => out.extend_from_slice(&px[..3]),
                        "bgr8" | "bgra8" => out.extend_from_slice(&[px[2], px[1], px[0]]),
                        _ => out.extend_from_slice(&[px[0], px[0], px[0]]),
                    }
                }
            }
            Ok((w, h, out))
        }
    }
}

/// Half-resolution "superpixel" demosaic: each 2×2 Bayer cell becomes one RGB pixel (green =
/// mean of the two greens). Cheap, alias-free, and the output is resized anyway.
fn debayer(
    bytes: &[u8],
    w: usize,
    h: usize,
    step: usize,
    pattern: &str,
) -> Result<(usize, usize, Vec<u8>), String> {
    let (ow, oh) = (w / 2, h / 2);
    if ow == 0 || oh == 0 {
        return Err("bayer image smaller than 2×2".into());
    }
    // Positions (dy, dx) of R and B in the 2×2 cell.
    let (r, b) = match pattern {
        "rggb" => ((0, 0), (1, 1)),
        "bggr" => ((1, 1), (0, 0)),
        "grbg" => ((0, 1), (1, 0)),
        "gbrg" => ((1, 0), (0, 1)),
        p => {
            return Err(format!(
                "bayer pattern `{p}` is not one of rggb, bggr, grbg, gbrg"
            ))
        }
    };
    let mut out = Vec::with_capacity(ow * oh * 3);
    for y in 0..oh {
        for x in 0..ow {
            let at = |dy: usize, dx: usize| bytes[(2 * y + dy) * step + 2 * x + dx] as u16;
            let g = (at(r.0, 1 - r.1) + at(1 - r.0, r.1)).div_ceil(2);
            out.extend_from_slice(&[at(r.0, r.1) as u8, g as u8, at(b.0, b.1) as u8]);
        }
    }
    Ok((ow, oh, out))
}

/// A decoded, resized frame: `height × width × 3` RGB8.
pub fn prepare(
    bytes: &[u8],
    kind: &FrameKind,
    width: u32,
    height: u32,
    scaling: JpegScaling,
) -> Result<Vec<u8>, String> {
    let is_jpeg = bytes.starts_with(&[0xFF, 0xD8]);
    let (w, h, px) = if scaling == JpegScaling::Dct && *kind == FrameKind::Compressed && is_jpeg {
        let d = ugv_jpeg::decode_draft(bytes, width, height)?;
        (d.width as usize, d.height as usize, d.pixels)
    } else {
        decode_rgb(bytes, kind)?
    };
    if (w, h) == (width as usize, height as usize) {
        return Ok(px);
    }
    Ok(resize_bilinear(
        &px,
        w,
        h,
        3,
        width as usize,
        height as usize,
    ))
}

/// PNG bytes of an RGB8 image (fast deflate, adaptive filters: deterministic).
pub fn png_rgb(px: &[u8], width: u32, height: u32) -> Vec<u8> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    use image::ImageEncoder;
    let mut out = Vec::with_capacity(px.len() / 2);
    PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Adaptive)
        .write_image(px, width, height, image::ExtendedColorType::Rgb8)
        .expect("in-memory PNG encoding of a well-sized buffer");
    out
}

/// 16-bit grayscale PNG bytes (range images, 4 mm per count).
pub fn png_gray16(values: &[u16], width: u32, height: u32) -> Vec<u8> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    use image::ImageEncoder;
    let mut be = Vec::with_capacity(values.len() * 2);
    for v in values {
        be.extend_from_slice(&v.to_be_bytes());
    }
    let mut out = Vec::new();
    PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Adaptive)
        .write_image(&be, width, height, image::ExtendedColorType::L16)
        .expect("in-memory PNG encoding of a well-sized buffer");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_encodings() {
        let kind = |e: &str, bpp: u32| FrameKind::Raw {
            width: 2,
            height: 1,
            encoding: e.into(),
            step: 2 * bpp + 1,
        };
        let (_, _, px) = decode_rgb(&[1, 2, 3, 4, 5, 6, 0], &kind("bgr8", 3)).unwrap();
        assert_eq!(px, vec![3, 2, 1, 6, 5, 4]);
        let (_, _, px) = decode_rgb(&[9, 8, 0], &kind("mono8", 1)).unwrap();
        assert_eq!(px, vec![9, 9, 9, 8, 8, 8]);
        assert!(decode_rgb(&[1, 2], &kind("rgb8", 3))
            .unwrap_err()
            .contains("too short"));
        assert!(decode_rgb(&[0; 16], &kind("yuv422", 2))
            .unwrap_err()
            .contains("not supported"));
        let bayer = FrameKind::Raw {
            width: 2,
            height: 2,
            encoding: "bayer_rggb8".into(),
            step: 2,
        };
        assert_eq!(
            decode_rgb(&[10, 20, 30, 40], &bayer).unwrap(),
            (1, 1, vec![10, 25, 40])
        );
    }

    #[test]
    fn png_roundtrip() {
        let px: Vec<u8> = (0..4 * 3 * 3).map(|i| i as u8).collect();
        let png = png_rgb(&px, 4, 3);
        let back = image::load_from_memory(&png).unwrap().to_rgb8();
        assert_eq!(back.into_raw(), px);
    }
}
