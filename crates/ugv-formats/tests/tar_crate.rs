//! Our deterministic ustar writer against the `tar` crate (issue #18: use the crate, or say
//! what it could not do). Two claims, both checked here:
//!
//! 1. Every shard member reads back through `tar::Archive` with its name (including names
//!    split into the ustar prefix), bytes, mode 0644, owner 0:0 and mtime 0.
//! 2. `tar::Builder` with `Header::new_ustar()` and the same fields set writes the same
//!    bytes except the header checksum field (bytes 148..156 of every header): the crate
//!    writes the sum as seven octal digits and a NUL (`0012345\0`), ours as six digits, a
//!    NUL and a space (`012345\0 `, the form GNU tar and the POSIX reference write). Both
//!    are valid ustar, but shards already published must stay byte-identical, so the writer
//!    stays ours (docs/architecture.md, Decisions).

use ugv_formats::write::tar::TarWriter;

/// Header checksum field of a ustar header block.
const CKSUM: std::ops::Range<usize> = 148..156;

/// The members a shard can hold: short and boundary names, names split into the prefix,
/// empty and block-boundary payloads.
fn members() -> Vec<(String, Vec<u8>)> {
    let payload = |n: usize| (0..n).map(|i| (i * 7 + 3) as u8).collect::<Vec<u8>>();
    vec![
        ("000001.json".to_string(), b"{\"a\":1}".to_vec()),
        ("000001.jpg".to_string(), payload(512)),
        ("000002.range.npy".to_string(), payload(513)),
        ("000002.empty".to_string(), Vec::new()),
        ("n".repeat(100), payload(1)),
        (format!("{}/{}", "d".repeat(120), "x.json"), payload(1000)),
        (
            format!("{}/{}", "p".repeat(155), "q".repeat(100)),
            payload(2),
        ),
    ]
}

fn ours(members: &[(String, Vec<u8>)]) -> Vec<u8> {
    let mut t = TarWriter::new(Vec::new());
    for (name, data) in members {
        t.append(name, data).unwrap();
    }
    t.finish().unwrap()
}

/// The same members through `tar::Builder`, every header field set as ours sets it.
fn crate_ustar(members: &[(String, Vec<u8>)]) -> Vec<u8> {
    let mut b = tar::Builder::new(Vec::new());
    for (name, data) in members {
        let mut h = tar::Header::new_ustar();
        h.set_path(name).unwrap();
        h.set_size(data.len() as u64);
        h.set_mode(0o644);
        h.set_uid(0);
        h.set_gid(0);
        h.set_mtime(0);
        h.set_entry_type(tar::EntryType::Regular);
        h.set_device_major(0).unwrap();
        h.set_device_minor(0).unwrap();
        h.set_cksum();
        b.append(&h, &data[..]).unwrap();
    }
    b.into_inner().unwrap()
}

/// Offsets of every header block in an archive of `members`.
fn header_offsets(members: &[(String, Vec<u8>)]) -> Vec<usize> {
    let mut at = 0usize;
    members
        .iter()
        .map(|(_, d)| {
            let h = at;
            at += TarWriter::<Vec<u8>>::member_size(d.len()) as usize;
            h
        })
        .collect()
}

#[test]
fn our_shards_read_back_through_the_tar_crate() {
    let members = members();
    let bytes = ours(&members);
    let mut archive = tar::Archive::new(&bytes[..]);
    let mut got = Vec::new();
    for e in archive.entries().unwrap() {
        let mut e = e.unwrap();
        let h = e.header();
        assert_eq!(h.entry_type(), tar::EntryType::Regular);
        assert_eq!(h.mode().unwrap(), 0o644);
        assert_eq!((h.uid().unwrap(), h.gid().unwrap()), (0, 0));
        assert_eq!(h.mtime().unwrap(), 0);
        assert!(h.as_ustar().is_some(), "a ustar header");
        // The crate checks each header's checksum while iterating; recompute it too.
        let block: &[u8; 512] = h.as_bytes();
        let stored = std::str::from_utf8(&block[148..154]).unwrap();
        assert_eq!(u32::from_str_radix(stored, 8).unwrap(), h.cksum().unwrap());
        let name = e.path().unwrap().to_string_lossy().into_owned();
        let mut data = Vec::new();
        std::io::Read::read_to_end(&mut e, &mut data).unwrap();
        got.push((name, data));
    }
    assert_eq!(got, members);
}

#[test]
fn the_tar_crate_differs_only_in_the_checksum_field() {
    let members = members();
    let (a, b) = (ours(&members), crate_ustar(&members));
    assert_eq!(a.len(), b.len(), "same layout and end-of-archive padding");
    let headers = header_offsets(&members);
    let mut differing = Vec::new();
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        if x != y {
            differing.push(i);
        }
    }
    for &i in &differing {
        let h = headers
            .iter()
            .rev()
            .find(|&&h| h <= i)
            .expect("after the first header");
        assert!(
            CKSUM.contains(&(i - h)),
            "byte {i} (header at {h}, field offset {}) differs: ours {:#04x}, crate {:#04x}",
            i - h,
            a[i],
            b[i]
        );
    }
    for &h in &headers {
        let (ours, theirs) = (
            &a[h + CKSUM.start..h + CKSUM.end],
            &b[h + CKSUM.start..h + CKSUM.end],
        );
        // Same sum, spelled differently: ours `dddddd\0 `, the crate's `ddddddd\0`.
        assert_eq!(ours[6..], [0, b' ']);
        assert_eq!(theirs[7], 0);
        let sum = |s: &[u8]| u32::from_str_radix(std::str::from_utf8(s).unwrap(), 8).unwrap();
        assert_eq!(sum(&ours[..6]), sum(&theirs[..7]));
        assert_ne!(ours, theirs);
    }
}
