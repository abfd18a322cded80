//! Deterministic POSIX ustar archives, the container of WebDataset shards.
//!
//! Every member is a regular file with mode 0644, owner 0:0 and mtime 0, so the same members
//! give the same bytes on any machine; the archive ends with the two zero blocks tar expects.
//!
//! Not the `tar` crate: its headers differ from these in the checksum field's spelling only
//! (seven digits and a NUL against six, a NUL and a space), and published shards must keep
//! their bytes; docs/architecture.md (Decisions) and `tests/tar_crate.rs` have the details.

use std::io::{self, Write};

const BLOCK: usize = 512;

/// Writes tar members to `W` in order.
pub struct TarWriter<W: Write> {
    out: W,
    bytes: u64,
}

fn octal(field: &mut [u8], value: u64) -> io::Result<()> {
    let digits = field.len() - 1;
    let s = format!("{value:0digits$o}");
    if s.len() > digits {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("tar: {value} does not fit {digits} octal digits"),
        ));
    }
    field[..digits].copy_from_slice(s.as_bytes());
    field[digits] = 0;
    Ok(())
}

/// The 512-byte ustar header of a regular file.
pub fn header(name: &str, size: u64) -> io::Result<[u8; BLOCK]> {
    let mut h = [0u8; BLOCK];
    let bytes = name.as_bytes();
    // Split long names at a '/' into prefix (155) and name (100), as ustar allows.
    let (prefix, base) = if bytes.len() <= 100 {
        (&[][..], bytes)
    } else {
        let cut = bytes[..bytes.len().min(156)]
            .iter()
            .rposition(|&b| b == b'/')
            .filter(|&i| bytes.len() - i - 1 <= 100)
            .ok_or_else(|| {
                io::Error::new(
                    io::ErrorKind::InvalidInput,
                    format!("tar: member name too long for ustar: {name}"),
                )
            })?;
        (&bytes[..cut], &bytes[cut + 1..])
    };
    h[..base.len()].copy_from_slice(base);
    octal(&mut h[100..108], 0o644)?;
    octal(&mut h[108..116], 0)?;
    octal(&mut h[116..124], 0)?;
    octal(&mut h[124..136], size)?;
    octal(&mut h[136..148], 0)?;
    h[156] = b'0';
    h[257..263].copy_from_slice(b"ustar\0");
    h[263..265].copy_from_slice(b"00");
    octal(&mut h[329..337], 0)?;
    octal(&mut h[337..345], 0)?;
    h[345..345 + prefix.len()].copy_from_slice(prefix);
    h[148..156].fill(b' ');
    let sum: u32 = h.iter().map(|&b| b as u32).sum();
    let s = format!("{sum:06o}\0 ");
    h[148..156].copy_from_slice(s.as_bytes());
    Ok(h)
}

impl<W: Write> TarWriter<W> {
    /// An empty archive writing to `out`.
    pub fn new(out: W) -> Self {
        TarWriter { out, bytes: 0 }
    }

    /// Bytes written so far.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// Appends a regular file member.
    pub fn append(&mut self, name: &str, data: &[u8]) -> io::Result<()> {
        let h = header(name, data.len() as u64)?;
        self.out.write_all(&h)?;
        self.out.write_all(data)?;
        let pad = (BLOCK - data.len() % BLOCK) % BLOCK;
        self.out.write_all(&[0u8; BLOCK][..pad])?;
        self.bytes += (BLOCK + data.len() + pad) as u64;
        Ok(())
    }

    /// Bytes a member of `len` bytes occupies in the archive.
    pub fn member_size(len: usize) -> u64 {
        (BLOCK + len.div_ceil(BLOCK) * BLOCK) as u64
    }

    /// Writes the end-of-archive blocks and returns the sink.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.write_all(&[0u8; 2 * BLOCK])?;
        self.bytes += 2 * BLOCK as u64;
        self.out.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_checksum_and_layout() {
        let h = header("000001.json", 5).unwrap();
        assert_eq!(&h[..11], b"000001.json");
        assert_eq!(&h[124..136], b"00000000005\0");
        assert_eq!(&h[257..263], b"ustar\0");
        let stored = std::str::from_utf8(&h[148..154]).unwrap();
        let mut copy = h;
        copy[148..156].fill(b' ');
        let sum: u32 = copy.iter().map(|&b| b as u32).sum();
        assert_eq!(u32::from_str_radix(stored, 8).unwrap(), sum);
    }

    #[test]
    fn archive_is_block_aligned() {
        let mut t = TarWriter::new(Vec::new());
        t.append("a.txt", b"hello").unwrap();
        t.append("a.bin", &[1u8; 600]).unwrap();
        let n = t.bytes();
        let v = t.finish().unwrap();
        assert_eq!(v.len() as u64, n + 1024);
        assert_eq!(v.len(), 512 + 512 + 512 + 1024 + 1024);
        assert_eq!(TarWriter::<Vec<u8>>::member_size(600), 512 + 1024);
    }

    #[test]
    fn long_names_use_the_prefix() {
        let name = format!("{}/{}", "d".repeat(120), "x.json");
        let h = header(&name, 0).unwrap();
        assert_eq!(&h[..6], b"x.json");
        assert_eq!(&h[345..465], "d".repeat(120).as_bytes());
        assert!(header(&"y".repeat(101), 0).is_err());
    }
}
