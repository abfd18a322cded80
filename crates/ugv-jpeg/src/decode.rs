//! DCT-scaled decoding through the TurboJPEG API (tjDecompress2 with a scaling factor, as
//! Pillow's `draft()` asks libjpeg for `scale_denom`). The functions are declared here:
//! mozjpeg-sys builds them (`turbojpeg_api`) but binds only the libjpeg API.

use std::cell::RefCell;
use std::ffi::{c_char, c_int, c_uchar, c_ulong, c_void, CStr};

// The TurboJPEG symbols live in the static library mozjpeg-sys builds and links.
use mozjpeg_sys as _;

type Handle = *mut c_void;
const TJPF_RGB: c_int = 0;
const TJCS_CMYK: c_int = 3;
const TJCS_YCCK: c_int = 4;

extern "C" {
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
    fn tjDestroy(handle: Handle) -> c_int;
    fn tjGetErrorStr2(handle: Handle) -> *mut c_char;
}

/// A TurboJPEG decompressor handle, one per thread.
struct Tj(Handle);

impl Drop for Tj {
    fn drop(&mut self) {
        // SAFETY: the handle came from tjInitDecompress and is destroyed once.
        unsafe {
            tjDestroy(self.0);
        }
    }
}

thread_local! {
    static DECOMPRESSOR: RefCell<Option<Tj>> = const { RefCell::new(None) };
}

/// This thread's decompressor, created on first use.
fn handle(cell: &RefCell<Option<Tj>>) -> Result<Handle, String> {
    let mut c = cell.borrow_mut();
    if c.is_none() {
        // SAFETY: tjInitDecompress has no preconditions; a null handle is checked.
        let h = unsafe { tjInitDecompress() };
        if h.is_null() {
            return Err("JPEG: tjInitDecompress failed".into());
        }
        *c = Some(Tj(h));
    }
    Ok(c.as_ref().expect("initialised above").0)
}

fn error(h: Handle) -> String {
    // SAFETY: TurboJPEG returns a NUL-terminated static or per-handle string.
    let msg = unsafe { CStr::from_ptr(tjGetErrorStr2(h)) };
    format!("JPEG: {}", msg.to_string_lossy())
}

/// Decodes a JPEG to RGB8 at 1/[`draft_scale`](crate::draft_scale) of its size (⌈w/s⌉ ×
/// ⌈h/s⌉, as Pillow), the reduction done in the IDCT. A warning from the decoder (truncated
/// or corrupt data) is an error, as it is in Pillow unless `LOAD_TRUNCATED_IMAGES` is set.
pub fn decode_draft(jpeg: &[u8], min_w: u32, min_h: u32) -> Result<crate::Rgb, String> {
    DECOMPRESSOR.with(|d| {
        let r = decode_with(handle(d)?, jpeg, min_w, min_h);
        if r.is_err() {
            // A handle that failed mid-header can be left in a state where the next header
            // read reports a 0×0 frame: the next frame gets a fresh one.
            *d.borrow_mut() = None;
        }
        r
    })
}

fn decode_with(h: Handle, jpeg: &[u8], min_w: u32, min_h: u32) -> Result<crate::Rgb, String> {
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
        return Err("CMYK/YCCK JPEG: only RGB, YCbCr and grayscale frames are supported".into());
    }
    if w <= 0 || ht <= 0 {
        return Err(format!("JPEG header gives a {w}×{ht} frame"));
    }
    let s = crate::draft_scale(w as u32, ht as u32, min_w, min_h);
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
    Ok(crate::Rgb {
        width: ow,
        height: oh,
        pixels: out,
    })
}
