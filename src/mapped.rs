//! Read-only file mappings read front to back: dropping the pages already consumed from the
//! resident set, so memory stays flat however large the file (the page cache keeps them).

/// Page size assumed when rounding ranges (4 KiB; larger pages only release less).
pub const PAGE: usize = 4096;

/// Drops the pages of `start..end` of `map` from this process's resident set: `start` is
/// rounded down to a page, `end` down too unless it is the mapping's end. A later access to a
/// dropped page faults it in again from the file, so nothing read changes.
pub fn release(map: &memmap2::Mmap, start: usize, end: usize) {
    let s = start / PAGE * PAGE;
    let e = if end >= map.len() {
        map.len()
    } else {
        end / PAGE * PAGE
    };
    if e > s {
        // SAFETY: the mapping is read-only and private to this process: after MADV_DONTNEED
        // a later access faults the page in again from the file, so no byte changes.
        let _ = unsafe { map.unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, s, e - s) };
    }
}
