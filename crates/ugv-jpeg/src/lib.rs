//! JPEG for ugvdata: libjpeg-turbo's TurboJPEG API when the build found it (a handful of
//! functions, declared here rather than pulling a binding crate that wants TurboJPEG 3).
//!
//! - Encoding (the simulator's camera): TurboJPEG, else the pure-Rust jpeg-encoder. Both
//!   write baseline 4:2:0 JFIF.
//! - Decoding at reduced scale in the DCT domain (build-dataset's `jpeg_scaling = "dct"`):
//!   TurboJPEG only, with the defaults Pillow's `Image.draft` uses (islow IDCT, fancy
//!   upsampling), so the pixels are the ones a Python user gets from Pillow.

/// Which encoder this build uses (recorded in simulate.json: bytes differ between them).
pub const ENCODER: &str = env!("UGV_JPEG_ENCODER");

/// The TurboJPEG library this build links ("libjpeg-turbo 2.1.5"), if any.
pub fn turbojpeg() -> Option<&'static str> {
    let s = env!("UGV_TURBOJPEG");
    (!s.is_empty()).then_some(s)
}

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

/// Decodes a JPEG to RGB8 at 1/[`draft_scale`] of its size (⌈w/s⌉ × ⌈h/s⌉, as Pillow), the
/// reduction done in the IDCT. A warning from the decoder (truncated or corrupt data) is an
/// error, as it is in Pillow unless `LOAD_TRUNCATED_IMAGES` is set.
pub fn decode_draft(jpeg: &[u8], min_width: u32, min_height: u32) -> Result<Rgb, String> {
    #[cfg(turbojpeg)]
    {
        turbo::decode_draft(jpeg, min_width, min_height)
    }
    #[cfg(not(turbojpeg))]
    {
        let _ = (jpeg, min_width, min_height);
        Err(
            "this build of ugvdata has no libjpeg-turbo (install libturbojpeg0-dev and rebuild)"
                .into(),
        )
    }
}

#[cfg(turbojpeg)]
mod turbo {
    use std::cell::RefCell;
    use std::ffi::{c_char, c_int, c_uchar, c_ulong, c_void, CStr};

    type Handle = *mut c_void;
    const TJPF_RGB: c_int = 0;
    const TJSAMP_420: c_int = 2;
    const TJCS_CMYK: c_int = 3;
    const TJCS_YCCK: c_int = 4;

    #[link(name = "turbojpeg")]
    extern "C" {
        fn tjInitCompress() -> Handle;
        #[allow(clippy::too_many_arguments)]
        fn tjCompress2(
            handle: Handle,
            src: *const c_uchar,
            width: c_int,
            pitch: c_int,
            height: c_int,
            pixel_format: c_int,
            jpeg_buf: *mut *mut c_uchar,
            jpeg_size: *mut c_ulong,
            subsamp: c_int,
            quality: c_int,
            flags: c_int,
        ) -> c_int;
        fn tjInitDecompress() -> Handle;
        fn tjDecompressHeader3(
            handle: Handle,
            jpeg_buf: *const c_uchar,
            jpeg_size: c_ulong,
            width: *mut c_int,
            height: *mut c_int,
            subsamp: *mut c_int,
            colorspace: *mut c_int,
        ) -> c_int;
        #[allow(clippy::too_many_arguments)]
        fn tjDecompress2(
            handle: Handle,
            jpeg_buf: *const c_uchar,
            jpeg_size: c_ulong,
            dst: *mut c_uchar,
            width: c_int,
            pitch: c_int,
            height: c_int,
            pixel_format: c_int,
            flags: c_int,
        ) -> c_int;
        fn tjFree(buf: *mut c_uchar);
        fn tjDestroy(handle: Handle) -> c_int;
        fn tjGetErrorStr2(handle: Handle) -> *mut c_char;
    }

    /// A TurboJPEG handle, one per thread and direction.
    struct Tj(Handle);

    impl Drop for Tj {
        fn drop(&mut self) {
            // SAFETY: the handle came from tjInit* and is destroyed once.
            unsafe {
                tjDestroy(self.0);
            }
        }
    }

    thread_local! {
        static COMPRESSOR: RefCell<Option<Tj>> = const { RefCell::new(None) };
        static DECOMPRESSOR: RefCell<Option<Tj>> = const { RefCell::new(None) };
    }

    /// This thread's handle in `cell`, created by `init` on first use.
    fn handle(
        cell: &RefCell<Option<Tj>>,
        init: unsafe extern "C" fn() -> Handle,
        name: &str,
    ) -> Result<Handle, String> {
        let mut c = cell.borrow_mut();
        if c.is_none() {
            // SAFETY: tjInit* have no preconditions; a null handle is checked.
            let h = unsafe { init() };
            if h.is_null() {
                return Err(format!("libjpeg-turbo: {name} failed"));
            }
            *c = Some(Tj(h));
        }
        Ok(c.as_ref().expect("initialised above").0)
    }

    fn error(h: Handle) -> String {
        // SAFETY: TurboJPEG returns a NUL-terminated static or per-handle string.
        let msg = unsafe { CStr::from_ptr(tjGetErrorStr2(h)) };
        format!("libjpeg-turbo: {}", msg.to_string_lossy())
    }

    pub fn decode_draft(jpeg: &[u8], min_w: u32, min_h: u32) -> Result<super::Rgb, String> {
        DECOMPRESSOR.with(|d| {
            let h = handle(d, tjInitDecompress, "tjInitDecompress")?;
            let (mut w, mut ht, mut sub, mut cs) = (0, 0, 0, 0);
            // SAFETY: the buffer and its length come from one slice; outputs are locals.
            let rc = unsafe {
                tjDecompressHeader3(
                    h,
                    jpeg.as_ptr(),
                    jpeg.len() as c_ulong,
                    &mut w,
                    &mut ht,
                    &mut sub,
                    &mut cs,
                )
            };
            if rc != 0 {
                return Err(error(h));
            }
            if cs == TJCS_CMYK || cs == TJCS_YCCK {
                return Err(
                    "CMYK/YCCK JPEG: only RGB, YCbCr and grayscale frames are supported".into(),
                );
            }
            if w <= 0 || ht <= 0 {
                return Err(format!("JPEG header gives a {w}×{ht} frame"));
            }
            let s = super::draft_scale(w as u32, ht as u32, min_w, min_h);
            let (ow, oh) = ((w as u32).div_ceil(s), (ht as u32).div_ceil(s));
            let mut out = vec![0u8; ow as usize * oh as usize * 3];
            // SAFETY: `out` holds ow*oh*3 bytes, the pitch is ow*3, and TurboJPEG picks the
            // scaling factor 1/s whose scaled size is exactly ow×oh (⌈w/s⌉, as it computes).
            let rc = unsafe {
                tjDecompress2(
                    h,
                    jpeg.as_ptr(),
                    jpeg.len() as c_ulong,
                    out.as_mut_ptr(),
                    ow as c_int,
                    (ow * 3) as c_int,
                    oh as c_int,
                    TJPF_RGB,
                    0,
                )
            };
            if rc != 0 {
                return Err(error(h));
            }
            Ok(super::Rgb {
                width: ow,
                height: oh,
                pixels: out,
            })
        })
    }

    pub fn encode(
        rgb: &[u8],
        width: u32,
        height: u32,
        quality: u8,
        out: &mut Vec<u8>,
    ) -> Result<(), String> {
        if rgb.len() != width as usize * height as usize * 3 {
            return Err(format!(
                "JPEG: {} bytes for a {width}x{height} RGB frame",
                rgb.len()
            ));
        }
        COMPRESSOR.with(|c| {
            let h = handle(c, tjInitCompress, "tjInitCompress")?;
            let mut buf: *mut c_uchar = std::ptr::null_mut();
            let mut size: c_ulong = 0;
            // SAFETY: `rgb` holds width*height*3 bytes (checked above); with a null buffer
            // TurboJPEG allocates the output, which is copied and freed with tjFree.
            let rc = unsafe {
                tjCompress2(
                    h,
                    rgb.as_ptr(),
                    width as c_int,
                    (width * 3) as c_int,
                    height as c_int,
                    TJPF_RGB,
                    &mut buf,
                    &mut size,
                    TJSAMP_420,
                    quality as c_int,
                    0,
                )
            };
            if rc != 0 {
                let msg = error(h);
                if !buf.is_null() {
                    // SAFETY: allocated by TurboJPEG.
                    unsafe { tjFree(buf) };
                }
                return Err(msg);
            }
            // SAFETY: on success `buf` holds `size` bytes.
            unsafe {
                out.extend_from_slice(std::slice::from_raw_parts(buf, size as usize));
                tjFree(buf);
            }
            Ok(())
        })
    }
}

/// JPEG-encodes an RGB8 frame (baseline, 4:2:0), appending to `out`.
pub fn encode_jpeg(
    rgb: &[u8],
    width: u32,
    height: u32,
    quality: u8,
    out: &mut Vec<u8>,
) -> Result<(), String> {
    #[cfg(turbojpeg)]
    {
        turbo::encode(rgb, width, height, quality, out)
    }
    #[cfg(not(turbojpeg))]
    {
        let enc = jpeg_encoder::Encoder::new(&mut *out, quality);
        enc.encode(
            rgb,
            width as u16,
            height as u16,
            jpeg_encoder::ColorType::Rgb,
        )
        .map_err(|e| format!("JPEG encoding failed: {e}"))
    }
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
        assert!(encode_jpeg(&rgb[1..], w, h, 80, &mut out).is_err() || cfg!(not(turbojpeg)));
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

    #[cfg(turbojpeg)]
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
        let err = decode_draft(&jpg[..jpg.len() / 2], 16, 12).unwrap_err();
        assert!(err.contains("libjpeg-turbo"), "{err}");
        assert!(decode_draft(b"not a jpeg", 16, 12).is_err());
    }
}
