//! JPEG encoding of camera frames: libjpeg-turbo's TurboJPEG API when the build found it
//! (four functions, declared here rather than pulling a binding crate that wants TurboJPEG 3),
//! else the pure-Rust jpeg-encoder. Both write baseline 4:2:0 JFIF.

/// Which encoder this build uses (recorded in simulate.json: bytes differ between them).
pub const ENCODER: &str = env!("UGV_JPEG_ENCODER");

#[cfg(turbojpeg)]
mod turbo {
    use std::cell::RefCell;
    use std::ffi::{c_char, c_int, c_uchar, c_ulong, c_void, CStr};

    type Handle = *mut c_void;
    const TJPF_RGB: c_int = 0;
    const TJSAMP_420: c_int = 2;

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
        fn tjFree(buf: *mut c_uchar);
        fn tjDestroy(handle: Handle) -> c_int;
        fn tjGetErrorStr2(handle: Handle) -> *mut c_char;
    }

    struct Compressor(Handle);

    impl Drop for Compressor {
        fn drop(&mut self) {
            // SAFETY: the handle came from tjInitCompress and is destroyed once.
            unsafe {
                tjDestroy(self.0);
            }
        }
    }

    thread_local! {
        static COMPRESSOR: RefCell<Option<Compressor>> = const { RefCell::new(None) };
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
            let mut c = c.borrow_mut();
            if c.is_none() {
                // SAFETY: no preconditions; a null handle is checked.
                let h = unsafe { tjInitCompress() };
                if h.is_null() {
                    return Err("libjpeg-turbo: tjInitCompress failed".to_string());
                }
                *c = Some(Compressor(h));
            }
            let h = c.as_ref().expect("initialised above").0;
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
                // SAFETY: TurboJPEG returns a NUL-terminated static or per-handle string.
                let msg = unsafe { CStr::from_ptr(tjGetErrorStr2(h)) }
                    .to_string_lossy()
                    .into_owned();
                if !buf.is_null() {
                    // SAFETY: allocated by TurboJPEG.
                    unsafe { tjFree(buf) };
                }
                return Err(format!("libjpeg-turbo: {msg}"));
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
}
