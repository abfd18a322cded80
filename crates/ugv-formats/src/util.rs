//! Small byte-reading helpers shared by the parsers.

/// Reads a little-endian u32 at `pos`, or `None` past the end.
pub(crate) fn le_u32(b: &[u8], pos: usize) -> Option<u32> {
    b.get(pos..pos.checked_add(4)?)
        .map(|s| u32::from_le_bytes(s.try_into().unwrap()))
}

/// Reads a little-endian u64 at `pos`, or `None` past the end.
pub(crate) fn le_u64(b: &[u8], pos: usize) -> Option<u64> {
    b.get(pos..pos.checked_add(8)?)
        .map(|s| u64::from_le_bytes(s.try_into().unwrap()))
}

/// Hex of the first bytes, for "unknown format" messages.
pub(crate) fn hex_prefix(b: &[u8], n: usize) -> String {
    b.iter()
        .take(n)
        .map(|x| format!("{x:02x}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Touches one byte per page of a mapped range so the calling thread (a read-ahead worker),
/// not the one that visits the bytes next, takes its page faults. On a page-cache-resident
/// file, mapping the pages is most of a raw read's time.
pub(crate) fn prefault(data: &[u8]) {
    let mut acc = 0u8;
    for b in data.iter().step_by(4096) {
        acc ^= *b;
    }
    std::hint::black_box(acc);
}

/// How a read-ahead worker makes a stored chunk ready: by faulting the mapped pages in (the
/// cheapest way while the kernel maps ~64 KiB per fault), or by copying the bytes out with
/// `pread` once the first chunks show it mapping far less per fault. Both happen: after
/// memory pressure the same page-cache-resident file took 127,000 faults instead of 18,600
/// for 1.17 GB, and a raw read 0.31–0.41 s instead of 0.14–0.17 s, while copying took
/// 0.17–0.24 s either way.
pub(crate) struct Fetch {
    probed: usize,
    faults: u64,
    copy: bool,
}

/// Tests set this to take the copying path from the first chunk (either path must deliver
/// the same bytes, so tests running alongside are unaffected).
#[cfg(test)]
pub(crate) static FORCE_COPY: std::sync::atomic::AtomicBool =
    std::sync::atomic::AtomicBool::new(false);

/// Bytes a worker prefaults before deciding between mapping and copying.
const PROBE_BYTES: usize = 8 << 20;
/// Faults per MiB above which copying wins (fault-around working: 16; failing: ~110–256).
const COPY_ABOVE_FAULTS_PER_MIB: u64 = 48;

impl Fetch {
    /// A fresh decision, made on the first chunks this worker prepares.
    pub(crate) fn new() -> Self {
        Fetch {
            probed: 0,
            faults: 0,
            #[cfg(test)]
            copy: FORCE_COPY.load(std::sync::atomic::Ordering::Relaxed),
            #[cfg(not(test))]
            copy: false,
        }
    }

    /// Whether this worker copies stored chunks out (decided after the probe).
    pub(crate) fn copying(&self) -> bool {
        self.copy
    }

    /// Faults the mapped bytes `data` in, counting the faults of the first [`PROBE_BYTES`]
    /// to decide whether later chunks are copied instead.
    pub(crate) fn fault_in(&mut self, data: &[u8]) {
        if self.probed >= PROBE_BYTES {
            prefault(data);
            return;
        }
        let before = thread_minor_faults();
        prefault(data);
        if let (Some(b), Some(a)) = (before, thread_minor_faults()) {
            self.faults += a.saturating_sub(b);
            self.probed += data.len();
            if self.probed >= PROBE_BYTES {
                let mib = (self.probed >> 20).max(1) as u64;
                self.copy = self.faults / mib > COPY_ABOVE_FAULTS_PER_MIB;
            }
        } else {
            // No fault counter here: keep mapping.
            self.probed = PROBE_BYTES;
        }
    }
}

/// Minor page faults of the calling thread so far (Linux), or `None`.
fn thread_minor_faults() -> Option<u64> {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: `rusage` is a plain C struct of integers (and `timeval`s of integers), for
        // which all-zero bytes are a valid value.
        let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: `ru` is a live, writable `rusage` owned by this frame, and RUSAGE_THREAD only
        // fills it with the calling thread's counters; nothing else is read or kept.
        if unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut ru) } == 0 {
            return Some(ru.ru_minflt as u64);
        }
    }
    None
}

/// Memory-maps a file read-only (an empty file maps to an empty slice).
pub(crate) fn map_file(path: &std::path::Path) -> crate::Result<Mapped> {
    let f = std::fs::File::open(path).map_err(|e| crate::Error::io(path, e))?;
    let len = f.metadata().map_err(|e| crate::Error::io(path, e))?.len();
    if len == 0 {
        return Ok(Mapped::Empty);
    }
    // SAFETY: logs are opened read-only; a concurrent writer truncating the file could fault,
    // which is the same contract every mmap-based log reader (mcap, rosbag) has.
    let m = unsafe { memmap2::Mmap::map(&f) }.map_err(|e| crate::Error::io(path, e))?;
    Ok(Mapped::Map(m, f))
}

/// A read-only file image.
pub(crate) enum Mapped {
    Empty,
    /// The mapping and the open file behind it (for copying ranges out with `pread`).
    Map(memmap2::Mmap, std::fs::File),
    /// Bytes already in memory (fuzzing, tests, data that never touched a file).
    Owned(Vec<u8>),
}

impl std::ops::Deref for Mapped {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            Mapped::Empty => &[],
            Mapped::Map(m, _) => m,
            Mapped::Owned(v) => v,
        }
    }
}

impl Mapped {
    /// Copies `data`, a range of this mapping, into `out` with `pread` (no page of the
    /// mapping is touched); false when the image is not a file, `data` is not inside it, or
    /// the read fails. Only `out`'s growth is zeroed.
    pub(crate) fn copy_out(&self, data: &[u8], out: &mut Vec<u8>) -> bool {
        let Mapped::Map(m, f) = self else {
            return false;
        };
        let base = m.as_ptr() as usize;
        let Some(offset) = (data.as_ptr() as usize).checked_sub(base) else {
            return false;
        };
        if offset + data.len() > m.len() {
            return false;
        }
        if out.len() < data.len() {
            out.resize(data.len(), 0);
        }
        out.truncate(data.len());
        #[cfg(unix)]
        {
            use std::os::unix::fs::FileExt;
            f.read_exact_at(out, offset as u64).is_ok()
        }
        #[cfg(not(unix))]
        {
            let _ = f;
            false
        }
    }

    /// Tells the kernel the file will be read front to back (more read-ahead).
    pub(crate) fn advise_sequential(&self) {
        if let Mapped::Map(m, _) = self {
            let _ = m.advise(memmap2::Advice::Sequential);
            let _ = m.advise(memmap2::Advice::NoHugePage);
        }
    }

    /// For a pass over the image front to back: once `data` (a slice of it) lies more than
    /// `step` bytes past `*released`, drops the pages before it and moves `*released` there.
    pub(crate) fn release_behind(&self, data: &[u8], released: &mut usize, step: usize) {
        let at = (data.as_ptr() as usize).saturating_sub(self.as_ptr() as usize);
        if at > *released + step {
            self.release(*released, at);
            *released = at;
        }
    }

    /// Drops the pages covering `start..end` from this process's resident set once they have
    /// been consumed, so RSS stays flat however large the file is (the page cache keeps
    /// them). Rounds outwards: a page dropped too early only faults in again.
    pub(crate) fn release(&self, start: usize, end: usize) {
        if let Mapped::Map(m, _) = self {
            const PAGE: usize = 4096;
            // The kernel maps pages around each fault (fault-around, 64 KiB), which re-maps
            // the tail of the range released last time: reach back over it.
            const FAULT_AROUND: usize = 128 << 10;
            let s = start.saturating_sub(FAULT_AROUND) / PAGE * PAGE;
            let e = (end.div_ceil(PAGE) * PAGE).min(m.len());
            if e > s {
                // SAFETY: the mapping is read-only and private to this reader; after
                // MADV_DONTNEED a later access simply faults the page in again from the file.
                let _ = unsafe {
                    m.unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, s, e - s)
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn copy_out_reads_the_mapped_range_from_the_file() {
        let p = std::env::temp_dir().join(format!("ugv-util-copy-{}", std::process::id()));
        let bytes: Vec<u8> = (0..100_000u32).map(|i| (i * 31 % 251) as u8).collect();
        std::fs::write(&p, &bytes).unwrap();
        let m = map_file(&p).unwrap();
        std::fs::remove_file(&p).ok();
        let mut out = vec![7u8; 10];
        assert!(m.copy_out(&m[5000..70_000], &mut out));
        assert_eq!(out, &bytes[5000..70_000]);
        // A shorter range into the same (longer) buffer.
        assert!(m.copy_out(&m[99_000..], &mut out));
        assert_eq!(out, &bytes[99_000..]);
        // Not a range of this mapping, or not a file: nothing is copied.
        assert!(!m.copy_out(&bytes[..10], &mut out));
        let owned = Mapped::Owned(bytes.clone());
        assert!(!owned.copy_out(&owned[..10], &mut out));
    }
}
