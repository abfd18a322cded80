//! Blob files: round trips, read-ahead, damage, and chunks that are ranges of a source log.

use super::*;

#[test]
fn round_trip_across_chunks() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("b.ublob");
    let mut w = BlobWriter::create(&p, 4096, 1).unwrap();
    let payloads: Vec<Vec<u8>> = (0..200u32)
        .map(|i| (0..(i * 37 % 1500)).map(|j| (i ^ j) as u8).collect())
        .collect();
    let refs: Vec<BlobRef> = payloads.iter().map(|p| w.put(p).unwrap()).collect();
    let FinishedBlob {
        chunks,
        size,
        sha256: sha,
        sources,
    } = w.finish().unwrap();
    assert!(sources.is_empty());
    assert_eq!(std::fs::metadata(&p).unwrap().len(), size);
    assert_eq!(crate::hash::sha256_file(&p).unwrap().1, sha);
    assert!(chunks > 10);
    let mut r = BlobReader::open(&p).unwrap();
    assert_eq!(r.chunks(), chunks as usize);
    for (i, rf) in refs.iter().enumerate().rev() {
        assert_eq!(r.get(*rf).unwrap(), &payloads[i][..]);
    }
    let bad = BlobRef {
        chunk: chunks,
        offset: 0,
        len: 1,
    };
    assert!(r.get(bad).is_err());
}

#[test]
fn read_ahead_returns_the_same_bytes_in_any_order() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("b.ublob");
    let mut w = BlobWriter::create(&p, 4096, 1).unwrap();
    let payloads: Vec<Vec<u8>> = (0..300u32)
        .map(|i| (0..(i * 53 % 1700)).map(|j| ((i * 7) ^ j) as u8).collect())
        .collect();
    let refs: Vec<BlobRef> = payloads.iter().map(|p| w.put(p).unwrap()).collect();
    let chunks = w.finish().unwrap().chunks;
    assert!(chunks > 20);
    let mut r = BlobReader::open(&p).unwrap();
    r.read_ahead().unwrap();
    for (i, rf) in refs.iter().enumerate() {
        assert_eq!(r.get(*rf).unwrap(), &payloads[i][..], "forward {i}");
    }
    // Every chunk after the first came from a helper.
    assert_eq!(r.ahead_hits, chunks - 1);
    // Out of order (chunks read ahead and never wanted are dropped), then forward again.
    let order: Vec<usize> = (0..refs.len())
        .rev()
        .step_by(7)
        .chain(0..refs.len())
        .collect();
    for i in order {
        assert_eq!(r.get(refs[i]).unwrap(), &payloads[i][..], "mixed {i}");
    }
    drop(r); // joins the helpers
}

#[test]
fn a_damaged_chunk_read_ahead_fails_when_it_is_wanted() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("b.ublob");
    let mut w = BlobWriter::create(&p, 4096, 1).unwrap();
    // Compressible payloads: every chunk is a zstd frame.
    let payloads: Vec<Vec<u8>> = (0..200u32).map(|i| vec![(i % 7) as u8; 900]).collect();
    let refs: Vec<BlobRef> = payloads.iter().map(|p| w.put(p).unwrap()).collect();
    w.finish().unwrap();
    let clean = BlobReader::open(&p).unwrap();
    let victim = 5u32;
    let Entry {
        offset: off,
        stored: csize,
        codec,
        ..
    } = clean.index()[victim as usize];
    assert_eq!(codec, CODEC_ZSTD);
    let mut bytes = std::fs::read(&p).unwrap();
    for b in &mut bytes[off as usize..(off + csize as u64) as usize] {
        *b ^= 0xA5;
    }
    std::fs::write(&p, &bytes).unwrap();
    let mut r = BlobReader::open(&p).unwrap();
    r.read_ahead().unwrap();
    for (i, rf) in refs.iter().enumerate() {
        match r.get(*rf) {
            Ok(got) => {
                assert_ne!(rf.chunk, victim, "payload {i}");
                assert_eq!(got, &payloads[i][..]);
            }
            Err(e) => {
                assert_eq!(rf.chunk, victim, "payload {i}: {e}");
                assert!(e.to_string().contains("chunk 5"), "{e}");
            }
        }
    }
}

#[test]
fn incompressible_chunks_are_stored_raw() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("b.ublob");
    let mut w = BlobWriter::create(&p, 4096, 1).unwrap();
    // xorshift noise does not compress; zeros do
    let mut x = 0x9e3779b97f4a7c15u64;
    let mut noise = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x as u8
    };
    let payloads: Vec<Vec<u8>> = (0..240)
        .map(|i| {
            if i < 40 {
                (0..1000).map(|_| noise()).collect()
            } else {
                vec![0u8; 1000]
            }
        })
        .collect();
    let refs: Vec<BlobRef> = payloads.iter().map(|p| w.put(p).unwrap()).collect();
    let size = w.finish().unwrap().size;
    let raw: usize = payloads.iter().map(|p| p.len()).sum();
    assert!(size as usize > 40 * 1000, "noise is stored raw");
    assert!((size as usize) < raw / 2, "zeros compress");
    let mut r = BlobReader::open(&p).unwrap();
    let codecs: Vec<u32> = r.index().iter().map(|e| e.codec).collect();
    assert_eq!(codecs[0], CODEC_RAW);
    assert_eq!(
        *codecs.last().unwrap(),
        CODEC_ZSTD,
        "zeros after the raw run compress: {codecs:?}"
    );
    for (i, rf) in refs.iter().enumerate() {
        assert_eq!(r.get(*rf).unwrap(), &payloads[i][..]);
    }
}

#[test]
fn truncated_file_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("b.ublob");
    let mut w = BlobWriter::create(&p, 4096, 1).unwrap();
    w.put(&[1, 2, 3]).unwrap();
    w.finish().unwrap();
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() - 3]).unwrap();
    let e = BlobReader::open(&p).err().unwrap().to_string();
    assert!(e.contains("not a complete blob file"), "{e}");
}

/// A fake log: noise bytes in a file, mapped as a log reader maps it.
struct Log {
    _dir: tempfile::TempDir,
    path: PathBuf,
    map: memmap2::Mmap,
}

fn log(len: usize) -> Log {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("drive.bag");
    let mut x = 0x2545f4914f6cdd1du64;
    let bytes: Vec<u8> = (0..len)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x as u8
        })
        .collect();
    std::fs::write(&path, &bytes).unwrap();
    let f = std::fs::File::open(&path).unwrap();
    // SAFETY: a private temporary file nothing else writes while it is mapped.
    let map = unsafe { memmap2::Mmap::map(&f) }.unwrap();
    Log {
        _dir: dir,
        path,
        map,
    }
}

fn origin(l: &Log) -> Origin {
    Origin::new(
        ugv_formats::Locator::of(0, &l.map),
        vec![(3, l.path.clone())],
    )
}

fn resolver(path: PathBuf) -> impl FnMut(u32) -> Result<OpenSource, BlobError> {
    move |n| {
        assert_eq!(n, 3, "the drive file number given to the writer");
        Ok(OpenSource {
            file: std::fs::File::open(&path).unwrap(),
            path: path.clone(),
        })
    }
}

/// Payload ranges of the fake log, with gaps of every size (some beyond `SPAN_GAP`) and a
/// step back (a log whose chunks are not in file order).
fn ranges() -> Vec<(usize, usize)> {
    let mut at = 100;
    let mut out = Vec::new();
    for i in 0..300usize {
        let len = 1 + i * 131 % 9000;
        out.push((at, len));
        at += len + [0, 17, 70_000, 5][i % 4];
        if i == 150 {
            at -= 40_000;
        }
    }
    out
}

#[test]
fn payloads_in_the_log_are_referenced_not_copied_and_read_back_exactly() {
    let l = log(12 << 20);
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("b.ublob");
    let mut w = BlobWriter::create(&p, 64 << 10, 1).unwrap();
    w.set_origin(Some(origin(&l))).unwrap();
    let copied: Vec<Vec<u8>> = (0..50u8).map(|i| vec![i; 300 + i as usize]).collect();
    let mut want: Vec<(BlobRef, Vec<u8>)> = Vec::new();
    for (i, &(at, len)) in ranges().iter().enumerate() {
        let bytes = &l.map[at..at + len];
        want.push((w.put(bytes).unwrap(), bytes.to_vec()));
        if i % 6 == 0 {
            // Bytes not in the log (decompressed, or built) are copied in between.
            let c = &copied[i / 6];
            want.push((w.put(c).unwrap(), c.clone()));
        }
    }
    let done = w.finish().unwrap();
    assert_eq!(done.sources, [3].into());
    let referenced: usize = ranges().iter().map(|r| r.1).sum();
    assert!(
        (done.size as usize) < referenced / 20,
        "the blob file holds the copies and the index only: {} bytes",
        done.size
    );
    let bytes = std::fs::read(&p).unwrap();
    assert_eq!(&bytes[bytes.len() - 8..], MAGIC_V2);
    // The index was spooled beside the file while it was written; nothing is left of that.
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left, ["b.ublob"]);

    let mut r = BlobReader::open_with(&p, &mut resolver(l.path.clone())).unwrap();
    let codecs: Vec<u32> = r.index().iter().map(|e| e.codec).collect();
    assert!(codecs.contains(&CODEC_SOURCE) && codecs.contains(&CODEC_ZSTD));
    // A source range never spans a gap wider than SPAN_GAP nor more than the chunk target.
    for e in r.index().iter().filter(|e| e.codec == CODEC_SOURCE) {
        assert!(e.raw as u64 <= (64 << 10) + 9000, "{e:?}");
    }
    for (rf, b) in want.iter().rev() {
        assert_eq!(r.get(*rf).unwrap(), &b[..]);
    }
    r.read_ahead().unwrap();
    for (rf, b) in &want {
        assert_eq!(r.get(*rf).unwrap(), &b[..]);
    }
    // Without the log, the file cannot be read, and says why.
    let e = BlobReader::open(&p).err().unwrap().to_string();
    assert!(e.contains("reference source file 3"), "{e}");
}

#[test]
fn a_log_changed_after_ingest_is_detected_by_the_range_crc() {
    let l = log(1 << 20);
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("b.ublob");
    let mut w = BlobWriter::create(&p, 64 << 10, 1).unwrap();
    w.set_origin(Some(origin(&l))).unwrap();
    let a = w.put(&l.map[1000..2000]).unwrap();
    let b = w.put(&l.map[500_000..600_000]).unwrap();
    w.finish().unwrap();
    let copy = dir.path().join("changed.bag");
    let mut bytes = l.map.to_vec();
    bytes[550_000] ^= 1;
    std::fs::write(&copy, &bytes).unwrap();
    let mut r = BlobReader::open_with(&p, &mut resolver(copy.clone())).unwrap();
    assert_eq!(
        r.get(a).unwrap(),
        &l.map[1000..2000],
        "an unchanged range reads"
    );
    let e = r.get(b).err().unwrap().to_string();
    assert!(
        e.contains("changed.bag") && e.contains("bytes 500000..600000") && e.contains("CRC-32"),
        "{e}"
    );
    // Cut short: refused when opened, before any range sizes a buffer.
    std::fs::write(&copy, &bytes[..550_000]).unwrap();
    let e = BlobReader::open_with(&p, &mut resolver(copy))
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("bytes 500000..600000")
            && e.contains("the file ends before them, at 550000 bytes"),
        "{e}"
    );
}

#[test]
fn regression_a_log_cut_short_while_ingested_is_refused_not_checksummed_short() {
    // The range CRCs are read with pread now (they were taken through a mapping, where a
    // range past the end could not be sliced); a short read must still be an error naming
    // the file and the range, never the CRC of fewer bytes.
    let l = log(1 << 20);
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("b.ublob");
    let mut w = BlobWriter::create(&p, 64 << 10, 1).unwrap();
    w.set_origin(Some(origin(&l))).unwrap();
    let f = std::fs::OpenOptions::new()
        .write(true)
        .open(&l.path)
        .unwrap();
    f.set_len(700_000).unwrap();
    let _ = w.put(&l.map[600_000..800_000]);
    let e = w
        .finish()
        .expect_err("a range past the end is refused")
        .to_string();
    assert!(
        e.contains("drive.bag") && e.contains("600000") && e.contains("700000 bytes now"),
        "{e}"
    );
}

#[test]
fn a_writer_without_references_writes_the_first_layout() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("b.ublob");
    let mut w = BlobWriter::create(&p, 4096, 1).unwrap();
    for i in 0..40u32 {
        w.put(&vec![i as u8; 700]).unwrap();
    }
    let done = w.finish().unwrap();
    let bytes = std::fs::read(&p).unwrap();
    assert_eq!(&bytes[..8], MAGIC);
    assert_eq!(&bytes[bytes.len() - 8..], MAGIC);
    let n = u32::from_le_bytes(bytes[bytes.len() - 12..bytes.len() - 8].try_into().unwrap());
    assert_eq!(n, done.chunks);
    // 20-byte entries: the first chunk's offset is 8, right after the magic.
    let index = bytes.len() - 12 - n as usize * ENTRY_V1;
    assert_eq!(
        u64::from_le_bytes(bytes[index..index + 8].try_into().unwrap()),
        8
    );
}

#[test]
fn an_empty_payload_gets_a_chunk_that_reads_back_empty() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("b.ublob");
    let mut w = BlobWriter::create(&p, 4096, 1).unwrap();
    let e = w.put(&[]).unwrap();
    w.finish().unwrap();
    let mut r = BlobReader::open(&p).unwrap();
    assert_eq!(r.get(e).unwrap(), &[] as &[u8]);
}

#[test]
fn damaged_index_or_chunks_give_errors_never_panics() {
    let l = log(256 << 10);
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("b.ublob");
    let mut w = BlobWriter::create(&p, 8 << 10, 1).unwrap();
    w.set_origin(Some(origin(&l))).unwrap();
    let mut refs = Vec::new();
    for i in 0..60usize {
        refs.push(w.put(&l.map[i * 3000..i * 3000 + 700]).unwrap());
        refs.push(w.put(&vec![i as u8; 500]).unwrap());
    }
    w.finish().unwrap();
    let clean = std::fs::read(&p).unwrap();
    let mut x = 0x9e3779b97f4a7c15u64;
    let mut next = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    for round in 0..400 {
        let mut bytes = clean.clone();
        match round % 3 {
            // flip bytes anywhere, the footer most often
            0 | 1 => {
                for _ in 0..1 + next() % 4 {
                    let n = bytes.len() as u64;
                    let at = if round % 3 == 0 {
                        next() % n
                    } else {
                        n - 1 - next() % 200.min(n)
                    };
                    bytes[at as usize] ^= 1 << (next() % 8);
                }
            }
            // cut short
            _ => bytes.truncate((next() % bytes.len() as u64) as usize),
        }
        let q = dir.path().join("damaged.ublob");
        std::fs::write(&q, &bytes).unwrap();
        let mut resolve = |_n: u32| {
            Ok(OpenSource {
                file: std::fs::File::open(&l.path).unwrap(),
                path: l.path.clone(),
            })
        };
        if let Ok(mut r) = BlobReader::open_with(&q, &mut resolve) {
            for rf in &refs {
                let _ = r.get(*rf);
            }
        }
    }
}
