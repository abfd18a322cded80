//! Baseline JPEG encoding through the libjpeg API, set up as libjpeg-turbo's `tjCompress2`
//! sets it up (so the bytes are the ones libjpeg-turbo writes), with mozjpeg's `JCP_FASTEST`
//! profile chosen before `jpeg_set_defaults`: mozjpeg's default profile would write
//! progressive, trellis-quantised files 12x slower.
//!
//! libjpeg reports errors by calling `error_exit`, which must not return. Ours unwinds (the
//! C is compiled with `-fexceptions`: mozjpeg-sys's `unwinding` feature) to a
//! `catch_unwind` here, which turns it into an `Err`.

use std::ffi::{c_int, c_uchar, c_ulong, c_void, CStr};
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};

use mozjpeg_sys as j;

extern "C" {
    /// `jpeg_mem_dest` allocates its output with malloc; the caller frees it.
    fn free(p: *mut c_void);
}

/// The message libjpeg's error manager formats, carried by the unwind.
struct LibjpegError(String);

unsafe extern "C-unwind" fn error_exit(cinfo: &mut j::jpeg_common_struct) {
    let buf = [0u8; 80];
    // SAFETY: `err` is the manager installed below; format_message writes a NUL-terminated
    // message of at most JMSG_LENGTH_MAX (80) bytes into `buf`.
    let msg = unsafe {
        if let Some(format) = (*cinfo.err).format_message {
            format(cinfo, &buf);
        }
        CStr::from_bytes_until_nul(&buf)
            .map(|m| m.to_string_lossy().into_owned())
            .unwrap_or_else(|_| "unknown libjpeg error".into())
    };
    // resume_unwind, not panic!: no panic hook message on stderr for an error we return.
    resume_unwind(Box::new(LibjpegError(msg)));
}

/// Frees the compressor (and its output buffer) however the encode ends.
struct Compressor {
    cinfo: j::jpeg_compress_struct,
    buf: *mut c_uchar,
    /// `buf` is valid only once `jpeg_finish_compress` returned: while the memory
    /// destination grows its buffer it frees the one `buf` points to and stores the new one
    /// only in `term_destination`. After an error (only out-of-memory, for a frame of the
    /// checked size) the buffer is leaked rather than freed twice.
    finished: bool,
}

impl Drop for Compressor {
    fn drop(&mut self) {
        // SAFETY: cinfo was created by jpeg_create_compress; destroying it once is valid in
        // any state, and after a finished compression buf is the malloc'd output buffer.
        unsafe {
            j::jpeg_destroy_compress(&mut self.cinfo);
            if self.finished && !self.buf.is_null() {
                free(self.buf.cast());
            }
        }
    }
}

/// JPEG-encodes an RGB8 frame (baseline, 4:2:0, JFIF), appending to `out`.
pub fn encode_jpeg(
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
    let mut err: Box<j::jpeg_error_mgr> = Box::new(
        // SAFETY: an all-zero jpeg_error_mgr is valid (null pointers, None callbacks);
        // jpeg_std_error fills it in.
        unsafe { std::mem::zeroed() },
    );
    let result = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: libjpeg's documented compression sequence on a zeroed struct whose error
        // manager outlives it; every row pointer points into `rgb`, which holds
        // width*height*3 bytes (checked above), and the compressor only reads through them.
        unsafe {
            let mut c = Box::new(Compressor {
                cinfo: std::mem::zeroed(),
                buf: std::ptr::null_mut(),
                finished: false,
            });
            c.cinfo.common.err = j::jpeg_std_error(&mut err);
            (*c.cinfo.common.err).error_exit = Some(error_exit);
            j::jpeg_create_compress(&mut c.cinfo);
            let mut size: c_ulong = 0;
            let buf_slot: *mut *mut c_uchar = &mut c.buf;
            j::jpeg_mem_dest(&mut c.cinfo, buf_slot, &mut size);
            c.cinfo.image_width = width;
            c.cinfo.image_height = height;
            c.cinfo.input_components = 3;
            c.cinfo.in_color_space = j::J_COLOR_SPACE::JCS_EXT_RGB;
            j::jpeg_c_set_int_param(
                &mut c.cinfo,
                j::J_INT_PARAM::JINT_COMPRESS_PROFILE,
                j::JINT_COMPRESS_PROFILE_VALUE::JCP_FASTEST as c_int,
            );
            j::jpeg_set_defaults(&mut c.cinfo);
            j::jpeg_set_quality(&mut c.cinfo, quality as c_int, 1);
            // tjCompress2's rule: the accurate DCT from quality 96 up, the fast one below.
            c.cinfo.dct_method = if quality >= 96 {
                j::J_DCT_METHOD::JDCT_ISLOW
            } else {
                j::J_DCT_METHOD::JDCT_IFAST
            };
            j::jpeg_set_colorspace(&mut c.cinfo, j::J_COLOR_SPACE::JCS_YCbCr);
            let comps = std::slice::from_raw_parts_mut(c.cinfo.comp_info, 3);
            for (i, comp) in comps.iter_mut().enumerate() {
                let f = if i == 0 { 2 } else { 1 };
                comp.h_samp_factor = f;
                comp.v_samp_factor = f;
            }
            j::jpeg_start_compress(&mut c.cinfo, 1);
            let rows: Vec<*const u8> = (0..height as usize)
                .map(|y| rgb.as_ptr().add(y * width as usize * 3))
                .collect();
            while (c.cinfo.next_scanline as usize) < rows.len() {
                let next = c.cinfo.next_scanline as usize;
                let left = (rows.len() - next) as u32;
                j::jpeg_write_scanlines(&mut c.cinfo, rows[next..].as_ptr() as _, left);
            }
            j::jpeg_finish_compress(&mut c.cinfo);
            c.finished = true;
            out.extend_from_slice(std::slice::from_raw_parts(c.buf, size as usize));
        }
    }));
    result.map_err(|e| match e.downcast::<LibjpegError>() {
        Ok(e) => format!("JPEG encoding failed: {}", e.0),
        Err(other) => resume_unwind(other),
    })
}
