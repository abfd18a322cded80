//! NumPy `.npy` (format 1.0) serialisation of little-endian arrays.

/// The bytes of an `.npy` file holding `data` (already little endian, C order) with element
/// type `descr` (`"<f4"`, `"|u1"`, ...) and `shape`.
pub fn npy_bytes(descr: &str, shape: &[usize], data: &[u8]) -> Vec<u8> {
    let mut out = npy_header(descr, shape, 0);
    out.extend_from_slice(data);
    out
}

/// The magic, version, length and header dict of an `.npy` file, padded with spaces to the
/// smallest multiple of 64 bytes that is at least `min_len` (numpy pads to 64; a writer that
/// rewrites the shape at the end asks for a fixed length so the data never moves).
pub fn npy_header(descr: &str, shape: &[usize], min_len: usize) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_txt = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    let mut header =
        format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_txt}, }}");
    // Magic (6) + version (2) + length (2) + header + '\n'.
    let unpadded = 10 + header.len() + 1;
    let total = unpadded.max(min_len).div_ceil(64) * 64;
    header.push_str(&" ".repeat(total - unpadded));
    header.push('\n');
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out
}

/// `.npy` bytes of a float32 array.
pub fn npy_f32(shape: &[usize], values: &[f32]) -> Vec<u8> {
    let mut data = Vec::with_capacity(values.len() * 4);
    for v in values {
        data.extend_from_slice(&v.to_le_bytes());
    }
    npy_bytes("<f4", shape, &data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_aligned_and_parsable() {
        let b = npy_f32(&[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
        assert_eq!((10 + hlen) % 64, 0);
        let h = std::str::from_utf8(&b[10..10 + hlen]).unwrap();
        assert!(h.contains("'shape': (2, 3)") && h.ends_with('\n'), "{h}");
        assert_eq!(b.len(), 10 + hlen + 24);
        assert_eq!(&b[10 + hlen..10 + hlen + 4], &1.0f32.to_le_bytes());
        let fixed = npy_header("<f4", &[0, 2, 16, 900], 128);
        assert_eq!(fixed.len(), 128);
        assert_eq!(
            fixed.len(),
            npy_header("<f4", &[123_456, 2, 16, 900], 128).len()
        );
        assert!(std::str::from_utf8(&npy_bytes("|u1", &[5], &[0; 5])[10..])
            .unwrap()
            .contains("(5,)"));
    }
}
