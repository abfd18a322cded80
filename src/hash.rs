//! sha256 helpers: file digests for manifests and stage input hashes.
//!
//! SHA-256 comes from `ring` (BoringSSL's assembly, with AVX2 and SHA-NI paths chosen at run
//! time): 1.3–1.5× the `sha2` crate's assembly on a CPU without SHA-NI, where hashing every
//! input byte was the largest part of `ingest` and every output byte a tenth of
//! `build-dataset`.
use std::io::Read;
use std::path::Path;

/// An incremental SHA-256.
#[derive(Clone)]
pub struct Sha256(ring::digest::Context);

impl Sha256 {
    /// A fresh digest.
    pub fn new() -> Self {
        Sha256(ring::digest::Context::new(&ring::digest::SHA256))
    }
    /// Feeds bytes.
    pub fn update(&mut self, b: impl AsRef<[u8]>) {
        self.0.update(b.as_ref());
    }
    /// The 32-byte digest.
    pub fn finalize(self) -> [u8; 32] {
        self.0
            .finish()
            .as_ref()
            .try_into()
            .expect("SHA-256 digests are 32 bytes")
    }
}

impl Default for Sha256 {
    fn default() -> Self {
        Self::new()
    }
}

/// Lower-case hex sha256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(ring::digest::digest(&ring::digest::SHA256, bytes).as_ref())
}

/// Hex digest builder.
pub struct Sha256Hex(Sha256);

impl Sha256Hex {
    /// A fresh digest.
    pub fn new() -> Self {
        Sha256Hex(Sha256::new())
    }
    /// Feeds bytes; each call is length-prefixed so ("ab","c") ≠ ("a","bc").
    pub fn update(&mut self, b: &[u8]) {
        self.0.update((b.len() as u64).to_le_bytes());
        self.0.update(b);
    }
    /// Lower-case hex.
    pub fn finish(self) -> String {
        hex(&self.0.finalize())
    }
}

impl Default for Sha256Hex {
    fn default() -> Self {
        Self::new()
    }
}

/// A writer that hashes everything written through it, so output files need no second
/// read to get their sha256. The digest is read through the [`HashHandle`], which works even
/// when the writer itself is owned (and never handed back) by another library.
pub struct HashingWriter<W> {
    inner: W,
    state: std::sync::Arc<std::sync::Mutex<(Sha256, u64)>>,
}

/// Reads the digest of a [`HashingWriter`] once writing is done.
pub struct HashHandle(std::sync::Arc<std::sync::Mutex<(Sha256, u64)>>);

impl<W: std::io::Write> HashingWriter<W> {
    /// Wraps `inner`.
    pub fn new(inner: W) -> (Self, HashHandle) {
        let state = std::sync::Arc::new(std::sync::Mutex::new((Sha256::new(), 0)));
        (
            HashingWriter {
                inner,
                state: state.clone(),
            },
            HashHandle(state),
        )
    }
}

impl HashHandle {
    /// (bytes written so far, hex sha256 of them).
    pub fn finish(&self) -> (u64, String) {
        let st = self.0.lock().expect("hash state");
        (st.1, hex(&st.0.clone().finalize()))
    }
}

impl<W: std::io::Write> std::io::Write for HashingWriter<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        let mut st = self.state.lock().expect("hash state");
        st.0.update(&buf[..n]);
        st.1 += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// Lower-case hex of bytes.
pub fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// Bytes per `read` while hashing: small enough that the copy out of the page cache lands in
/// the core's L2 and the hash reads it from there. Measured on the 655 MB peer bag (tmpfs,
/// AMD EPYC, SHA-NI): 0.49–0.50 s with 64–128 KiB reads against 0.70 s with 192 KiB–8 MiB
/// reads (a cliff: the copy then streams through memory, 0.27 s of system time instead of
/// 0.08 s) and 0.59 s through a mapping (page faults). 64 KiB leaves room on cores with a
/// 256 KiB L2.
pub const READ_STEP: usize = 64 << 10;

/// (size, hex sha256) of a file, streamed in [`READ_STEP`] reads (memory stays flat however
/// large the file: the page cache holds the file, not this process).
pub fn sha256_file(path: &Path) -> std::io::Result<(u64, String)> {
    sha256_file_unless(path, &std::sync::atomic::AtomicBool::new(false))
}

/// [`sha256_file`], giving up with `ErrorKind::Interrupted` once `stop` is set (a run that
/// failed elsewhere need not finish hashing a 40 GB log).
pub fn sha256_file_unless(
    path: &Path,
    stop: &std::sync::atomic::AtomicBool,
) -> std::io::Result<(u64, String)> {
    let mut f = std::fs::File::open(path)?;
    advise_sequential(&f);
    let mut h = Sha256::new();
    let mut buf = vec![0u8; READ_STEP];
    let mut size = 0u64;
    loop {
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(std::io::Error::new(
                std::io::ErrorKind::Interrupted,
                "hashing stopped",
            ));
        }
        let n = match f.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        size += n as u64;
        h.update(&buf[..n]);
    }
    Ok((size, hex(&h.finalize())))
}

/// Tells the kernel a file is read front to back (a larger readahead on disks).
pub fn advise_sequential(f: &std::fs::File) {
    #[cfg(target_os = "linux")]
    {
        use std::os::fd::AsRawFd;
        // SAFETY: a plain advisory call on a file descriptor this function borrows.
        let _ = unsafe { libc::posix_fadvise(f.as_raw_fd(), 0, 0, libc::POSIX_FADV_SEQUENTIAL) };
    }
    #[cfg(not(target_os = "linux"))]
    let _ = f;
}

#[cfg(test)]
mod tests {
    #[test]
    fn known_digest() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("x");
        std::fs::write(&p, b"abc").unwrap();
        let (n, h) = super::sha256_file(&p).unwrap();
        assert_eq!(n, 3);
        assert_eq!(
            h,
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        assert_eq!(super::sha256_hex(b"abc"), h);
        // A file hashed over several reads and a partial last one.
        let big: Vec<u8> = (0..(super::READ_STEP * 5 + 12_345))
            .map(|i| (i * 7 % 251) as u8)
            .collect();
        std::fs::write(&p, &big).unwrap();
        assert_eq!(
            super::sha256_file(&p).unwrap(),
            (big.len() as u64, super::sha256_hex(&big))
        );
        // Stopped: an error, not the hash of what was read so far.
        let stop = std::sync::atomic::AtomicBool::new(true);
        let e = super::sha256_file_unless(&p, &stop).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::Interrupted);
        // FIPS 180-2's two-block message, fed in uneven pieces through the writer.
        use std::io::Write;
        let (mut w, handle) = super::HashingWriter::new(Vec::new());
        let msg = b"abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq";
        for piece in msg.chunks(7) {
            w.write_all(piece).unwrap();
        }
        assert_eq!(
            handle.finish(),
            (
                56,
                "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1".to_string()
            )
        );
    }
}
