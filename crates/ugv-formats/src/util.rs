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
    Ok(Mapped::Map(m))
}

/// A read-only file image.
pub(crate) enum Mapped {
    Empty,
    Map(memmap2::Mmap),
    /// Bytes already in memory (fuzzing, tests, data that never touched a file).
    Owned(Vec<u8>),
}

impl std::ops::Deref for Mapped {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            Mapped::Empty => &[],
            Mapped::Map(m) => m,
            Mapped::Owned(v) => v,
        }
    }
}

impl Mapped {
    /// Tells the kernel the file will be read front to back (more read-ahead).
    pub(crate) fn advise_sequential(&self) {
        if let Mapped::Map(m) = self {
            let _ = m.advise(memmap2::Advice::Sequential);
            let _ = m.advise(memmap2::Advice::NoHugePage);
        }
    }

    /// Drops the pages covering `start..end` from this process's resident set once they have
    /// been consumed, so RSS stays flat however large the file is (the page cache keeps
    /// them). Rounds outwards: a page dropped too early only faults in again.
    pub(crate) fn release(&self, start: usize, end: usize) {
        if let Mapped::Map(m) = self {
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
