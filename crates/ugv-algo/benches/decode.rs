//! LiDAR decode throughput, without a benchmark framework. Built by
//! `cargo bench -p ugv-algo --bench decode --no-run` (or `cargo build --release -p ugv-algo
//! --benches`); `bench/lidar_vs_velodyne_decoder.py` runs it beside velodyne_decoder.
//!
//! ```text
//! decode [--pcap PATH | --raw PATH] [--mode MODE[,MODE..]] [--threads N] [--warmup W]
//!        [--repeat R] [--config vd|default] [--min-packets N] [--json] [--digest]
//! ```
//!
//! Input: a pcap (data packets on UDP 2368, with capture times) or raw concatenated 1206-byte
//! payloads (no host times). Default: einride's `recording.bin` from `../shared/realdata`,
//! repeated to `--min-packets` (default 100 000) packets. Payloads are copied into memory
//! before any timing.
//!
//! Modes (default `decode,scans,range`, plus `e2e,e2e-range` for a pcap):
//! - `decode`: packet → points only, every packet into one reused [`PointBuffer`].
//! - `scans`: payloads in memory → [`ScanAssembler`] → scans (velodyne_decoder's
//!   `StreamDecoder`).
//! - `range`: `scans` plus one [`RangeImage`] per scan.
//! - `e2e`: pcap file → `ugv_formats` pcap reader (open, which scans the file once, then
//!   read) → scans (velodyne_decoder's `read_pcap`).
//! - `e2e-range`: `e2e` plus one range image per scan.
//!
//! `--threads N` (in-memory modes): the packets are cut into N contiguous chunks, one
//! decoder / assembler per chunk on its own thread (`std::thread::scope`); each cut adds a
//! partial scan at the seam, points are the same.
//!
//! `--config vd` (default) matches velodyne_decoder 3.1's defaults so both sides count the
//! same points and scans: ranges 0.1..200 m, one rotation rate per packet, packet-granular
//! cuts at 180°, scans split at gaps of 300 ms. `--config default` is ugvdata's own default
//! (0.3..300 m, next-block interpolation, block-granular cuts).
//!
//! A counting global allocator reports allocations (and bytes) during the timed runs, after
//! `--warmup` untimed runs. Output: one line per timed run (`--json`: one JSON object).
//! `--digest` also prints a hash of every decoded point's columns (`decode` output), to
//! check that a change to the decoder keeps its output bit for bit.

use std::alloc::{GlobalAlloc, Layout, System};
use std::hint::black_box;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::time::Instant;

use ugv_algo::lidar::packet::{packets_from_raw_payloads, DecoderOptions};
use ugv_algo::lidar::{
    AzimuthInterpolation, Calibration, CutGranularity, Model, PacketDecoder, PointBuffer,
    RangeFilter, RangeImage, RangeImageConfig, ScanAssembler, ScanConfig,
};
use ugv_formats::pcap::{PcapFile, DATA_CONNECTION};
use ugv_formats::{Filter, LogReader};

/// Counts every allocation and reallocation.
struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);
static BYTES: AtomicU64 = AtomicU64::new(0);

// SAFETY: every method forwards to `System` with the caller's arguments unchanged and returns
// its result, so `Counting` upholds exactly the `GlobalAlloc` contract `System` does; the
// counters are atomics and never allocate.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Relaxed);
        BYTES.fetch_add(l.size() as u64, Relaxed);
        // SAFETY: the caller guarantees `l` has non-zero size, as `GlobalAlloc::alloc` requires.
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Relaxed);
        BYTES.fetch_add(l.size() as u64, Relaxed);
        // SAFETY: the caller guarantees `l` has non-zero size, as `alloc_zeroed` requires.
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Relaxed);
        BYTES.fetch_add(new as u64, Relaxed);
        // SAFETY: the caller guarantees `p` came from this allocator (hence `System`) with
        // layout `l`, and that `new` is non-zero and does not overflow when rounded to `l`'s align.
        unsafe { System.realloc(p, l, new) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: the caller guarantees `p` came from this allocator (hence `System`) with
        // layout `l` and is not used again.
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    Decode,
    Scans,
    Range,
    E2e,
    E2eRange,
}

impl Mode {
    fn parse(s: &str) -> Mode {
        match s {
            "decode" => Mode::Decode,
            "scans" => Mode::Scans,
            "range" => Mode::Range,
            "e2e" => Mode::E2e,
            "e2e-range" => Mode::E2eRange,
            _ => usage(&format!("unknown mode {s:?}")),
        }
    }
    fn name(self) -> &'static str {
        match self {
            Mode::Decode => "decode",
            Mode::Scans => "scans",
            Mode::Range => "range",
            Mode::E2e => "e2e",
            Mode::E2eRange => "e2e-range",
        }
    }
    fn reads_file(self) -> bool {
        matches!(self, Mode::E2e | Mode::E2eRange)
    }
    fn images(self) -> bool {
        matches!(self, Mode::Range | Mode::E2eRange)
    }
}

fn usage(why: &str) -> ! {
    eprintln!(
        "decode bench: {why}\nusage: decode [--pcap PATH | --raw PATH] [--mode decode,scans,range,e2e,e2e-range] \
         [--threads N] [--warmup W] [--repeat R] [--config vd|default] [--min-packets N] [--json] [--digest]"
    );
    std::process::exit(2)
}

struct Args {
    pcap: Option<PathBuf>,
    raw: Option<PathBuf>,
    modes: Option<Vec<Mode>>,
    threads: usize,
    warmup: usize,
    repeat: usize,
    vd_config: bool,
    min_packets: usize,
    json: bool,
    digest: bool,
}

fn args() -> Args {
    let mut a = Args {
        pcap: None,
        raw: None,
        modes: None,
        threads: 1,
        warmup: 1,
        repeat: 1,
        vd_config: true,
        min_packets: 100_000,
        json: false,
        digest: false,
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut val = |name: &str| {
            it.next()
                .unwrap_or_else(|| usage(&format!("{name} needs a value")))
        };
        let num = |s: String, name: &str| -> usize {
            s.parse()
                .unwrap_or_else(|_| usage(&format!("{name} {s:?} is not a number")))
        };
        match arg.as_str() {
            // `cargo bench` passes this to harness = false benches.
            "--bench" => {}
            "--pcap" => a.pcap = Some(val("--pcap").into()),
            "--raw" => a.raw = Some(val("--raw").into()),
            "--mode" => a.modes = Some(val("--mode").split(',').map(Mode::parse).collect()),
            "--threads" => a.threads = num(val("--threads"), "--threads").max(1),
            "--warmup" => a.warmup = num(val("--warmup"), "--warmup"),
            "--repeat" => a.repeat = num(val("--repeat"), "--repeat").max(1),
            "--min-packets" => a.min_packets = num(val("--min-packets"), "--min-packets"),
            "--config" => {
                a.vd_config = match val("--config").as_str() {
                    "vd" => true,
                    "default" => false,
                    c => usage(&format!("unknown config {c:?}")),
                }
            }
            "--json" => a.json = true,
            "--digest" => a.digest = true,
            "-h" | "--help" => usage("help"),
            s if !s.starts_with('-') && a.raw.is_none() && a.pcap.is_none() => {
                a.raw = Some(s.into())
            }
            s => usage(&format!("unknown argument {s:?}")),
        }
    }
    a
}

/// Data payloads (and capture times, ns) of a pcap, in file order.
fn read_pcap_packets(path: &Path) -> (Vec<Vec<u8>>, Vec<Option<i64>>) {
    let mut f = PcapFile::open(path).unwrap_or_else(|e| usage(&format!("{}: {e}", path.display())));
    let (mut data, mut host) = (Vec::new(), Vec::new());
    f.read(&Filter::default(), &mut |m| {
        if m.connection == DATA_CONNECTION && m.data.len() == 1206 {
            data.push(m.data.to_vec());
            host.push(Some(m.log_time_ns as i64));
        }
        ControlFlow::Continue(())
    })
    .unwrap_or_else(|e| usage(&format!("{}: {e}", path.display())));
    (data, host)
}

#[derive(Debug, Default, Clone, Copy)]
struct Counts {
    packets: u64,
    bad: u64,
    points: u64,
    scans: u64,
    images: u64,
    image_cells: u64,
}

impl std::ops::AddAssign for Counts {
    fn add_assign(&mut self, o: Counts) {
        self.packets += o.packets;
        self.bad += o.bad;
        self.points += o.points;
        self.scans += o.scans;
        self.images += o.images;
        self.image_cells += o.image_cells;
    }
}

struct Setup {
    decoder: PacketDecoder,
    scan_cfg: ScanConfig,
    image_cfg: RangeImageConfig,
}

fn setup(vd: bool) -> Setup {
    let (decoder, scan_cfg) = if vd {
        let opts = DecoderOptions {
            range: RangeFilter {
                min_m: 0.1,
                max_m: 200.0,
            },
            azimuths_only: false,
            interpolation: AzimuthInterpolation::PacketRate,
        };
        let dec = PacketDecoder::new(Model::Vlp16, Calibration::vlp16(), opts).expect("decoder");
        let cfg = ScanConfig {
            cut_angle_deg: 180.0,
            granularity: CutGranularity::Packet,
            split_gap_ms: 300.0,
            ..ScanConfig::default()
        };
        (dec, cfg)
    } else {
        (PacketDecoder::builtin(Model::Vlp16), ScanConfig::default())
    };
    let image_cfg = RangeImageConfig::new(decoder.calibration().ring_elevations_deg());
    Setup {
        decoder,
        scan_cfg,
        image_cfg,
    }
}

fn device_ns(p: &[u8]) -> i64 {
    u32::from_le_bytes([p[1200], p[1201], p[1202], p[1203]]) as i64 * 1000
}

/// Packet decoding only.
fn run_decode(s: &Setup, packets: &[Vec<u8>], first: u64) -> Counts {
    let mut out = PointBuffer::with_capacity(384);
    let mut c = Counts::default();
    for (i, p) in packets.iter().enumerate() {
        out.clear();
        c.packets += 1;
        match s
            .decoder
            .decode(first + i as u64, p, device_ns(p), &mut out)
        {
            Ok(info) => c.points += info.points() as u64,
            Err(_) => c.bad += 1,
        }
        black_box(&out);
    }
    c
}

/// A scan sink: counts, and makes a range image when asked.
struct Sink<'a> {
    s: &'a Setup,
    img: Option<RangeImage>,
    c: Counts,
}

impl<'a> Sink<'a> {
    fn new(s: &'a Setup, images: bool) -> Self {
        Sink {
            s,
            img: images.then(|| RangeImage::new(&s.image_cfg).expect("range image")),
            c: Counts::default(),
        }
    }
    fn drain(&mut self, asm: &mut ScanAssembler) {
        while let Some(scan) = asm.pop() {
            self.scan(scan);
        }
    }
    fn finish(&mut self, mut asm: ScanAssembler) {
        self.drain(&mut asm);
        while let Some(scan) = asm.finish() {
            self.scan(scan);
        }
        let st = asm.stats();
        self.c.packets += st.packets;
        self.c.bad += st.bad_packets;
        black_box(asm.clock_summary());
    }
    fn scan(&mut self, scan: ugv_algo::lidar::Scan) {
        self.c.scans += 1;
        self.c.points += scan.points.len() as u64;
        if let Some(img) = &mut self.img {
            img.clear();
            self.c.image_cells += img.add_points(&scan.points, &self.s.image_cfg) as u64;
            self.c.images += 1;
            black_box(&*img);
        }
        black_box(scan);
    }
}

/// Payloads in memory → scans (→ range images).
fn run_scans(s: &Setup, packets: &[Vec<u8>], host: &[Option<i64>], images: bool) -> Counts {
    let mut asm = ScanAssembler::new(s.decoder.clone(), s.scan_cfg).expect("assembler");
    let mut sink = Sink::new(s, images);
    for (p, h) in packets.iter().zip(host) {
        let _ = asm.push(p, *h);
        sink.drain(&mut asm);
    }
    sink.finish(asm);
    sink.c
}

/// Pcap file → scans (→ range images).
fn run_e2e(s: &Setup, path: &Path, images: bool) -> Counts {
    let mut f = PcapFile::open(path).expect("open pcap");
    let mut asm = ScanAssembler::new(s.decoder.clone(), s.scan_cfg).expect("assembler");
    let mut sink = Sink::new(s, images);
    f.read(&Filter::default(), &mut |m| {
        if m.connection == DATA_CONNECTION {
            let _ = asm.push(&m.data, Some(m.log_time_ns as i64));
            sink.drain(&mut asm);
        }
        ControlFlow::Continue(())
    })
    .expect("read pcap");
    sink.finish(asm);
    sink.c
}

fn run(
    mode: Mode,
    s: &Setup,
    threads: usize,
    packets: &[Vec<u8>],
    host: &[Option<i64>],
    pcap: Option<&Path>,
) -> Counts {
    if mode.reads_file() {
        return run_e2e(s, pcap.expect("e2e modes need --pcap"), mode.images());
    }
    let one = |from: usize, to: usize| match mode {
        Mode::Decode => run_decode(s, &packets[from..to], from as u64),
        _ => run_scans(s, &packets[from..to], &host[from..to], mode.images()),
    };
    if threads == 1 {
        return one(0, packets.len());
    }
    let chunk = packets.len().div_ceil(threads);
    let mut total = Counts::default();
    std::thread::scope(|sc| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let (from, to) = (
                    (t * chunk).min(packets.len()),
                    ((t + 1) * chunk).min(packets.len()),
                );
                sc.spawn(move || one(from, to))
            })
            .collect();
        for h in handles {
            total += h.join().expect("bench thread");
        }
    });
    total
}

/// FNV-1a over every column of every decoded point: a fingerprint of the decoder's output,
/// to check that a faster decoder gives the same bits.
fn digest(s: &Setup, packets: &[Vec<u8>]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
        }
    };
    let mut out = PointBuffer::with_capacity(384);
    for (i, p) in packets.iter().enumerate() {
        out.clear();
        if s.decoder
            .decode(i as u64, p, device_ns(p), &mut out)
            .is_err()
        {
            eat(b"bad");
            continue;
        }
        for k in 0..out.len() {
            eat(&out.x[k].to_bits().to_le_bytes());
            eat(&out.y[k].to_bits().to_le_bytes());
            eat(&out.z[k].to_bits().to_le_bytes());
            eat(&[out.intensity[k], out.laser[k], out.return_type[k] as u8]);
            eat(&out.ring[k].to_le_bytes());
            eat(&out.time_ns[k].to_le_bytes());
            eat(&out.azimuth[k].to_le_bytes());
            eat(&out.range_m[k].to_bits().to_le_bytes());
        }
    }
    h
}

/// Points after the zero-range drop alone (no range filter): non-zero distance counts.
fn nonzero_returns(packets: &[Vec<u8>]) -> u64 {
    packets
        .iter()
        .map(|p| {
            (0..12)
                .flat_map(|b| (0..32).map(move |ch| b * 100 + 4 + ch * 3))
                .filter(|&o| p[o] != 0 || p[o + 1] != 0)
                .count() as u64
        })
        .sum()
}

fn main() {
    let a = args();
    let (packets, host, pcap): (Vec<Vec<u8>>, Vec<Option<i64>>, Option<PathBuf>) =
        match (&a.pcap, &a.raw) {
            (Some(p), _) => {
                let (d, h) = read_pcap_packets(p);
                (d, h, Some(p.clone()))
            }
            (None, raw) => {
                let path = raw.clone().unwrap_or_else(|| {
                    manifest_dir().join(
                        "../../../shared/realdata/velodyne-pcap/einride-vlp16-go/recording.bin",
                    )
                });
                let Ok(bytes) = std::fs::read(&path) else {
                    eprintln!("bench: {} not found; pass --pcap or --raw", path.display());
                    return;
                };
                let one: Vec<Vec<u8>> = packets_from_raw_payloads(&bytes)
                    .unwrap_or_else(|e| usage(&format!("{}: {e}", path.display())))
                    .map(|p| p.to_vec())
                    .collect();
                let reps = a.min_packets.div_ceil(one.len().max(1)).max(1);
                let n = one.len() * reps;
                let d: Vec<Vec<u8>> = one.iter().cycle().take(n).cloned().collect();
                (d, vec![None; n], None)
            }
        };
    let modes = a.modes.clone().unwrap_or_else(|| {
        let mut m = vec![Mode::Decode, Mode::Scans, Mode::Range];
        if pcap.is_some() {
            m.extend([Mode::E2e, Mode::E2eRange]);
        }
        m
    });
    if modes.iter().any(|m| m.reads_file()) && pcap.is_none() {
        usage("e2e modes need --pcap");
    }
    let s = setup(a.vd_config);
    let input = pcap
        .as_ref()
        .or(a.raw.as_ref())
        .map(|p| p.display().to_string());
    let nonzero = nonzero_returns(&packets);
    let fingerprint = if a.digest {
        format!("{:016x}", digest(&s, &packets))
    } else {
        String::new()
    };
    if a.json {
        println!(
            "{{\"kind\":\"input\",\"path\":{:?},\"packets\":{},\"nonzero_returns\":{},\"config\":\"{}\",\"digest\":\"{fingerprint}\"}}",
            input.unwrap_or_default(),
            packets.len(),
            nonzero,
            if a.vd_config { "vd" } else { "default" }
        );
    } else {
        println!(
            "input: {} packets, {nonzero} non-zero returns, config {}{}",
            packets.len(),
            if a.vd_config { "vd" } else { "default" },
            if a.digest {
                format!(", decode digest {fingerprint}")
            } else {
                String::new()
            }
        );
    }
    for &mode in &modes {
        let threads = if mode.reads_file() { 1 } else { a.threads };
        for _ in 0..a.warmup {
            black_box(run(mode, &s, threads, &packets, &host, pcap.as_deref()));
        }
        for rep in 0..a.repeat {
            let (a0, b0) = (ALLOCS.load(Relaxed), BYTES.load(Relaxed));
            let t = Instant::now();
            let c = run(mode, &s, threads, &packets, &host, pcap.as_deref());
            let secs = t.elapsed().as_secs_f64();
            let allocs = ALLOCS.load(Relaxed) - a0;
            let bytes = BYTES.load(Relaxed) - b0;
            if a.json {
                println!(
                    "{{\"kind\":\"run\",\"mode\":\"{}\",\"threads\":{threads},\"rep\":{rep},\"seconds\":{secs:.6},\
                     \"packets\":{},\"bad_packets\":{},\"points\":{},\"scans\":{},\"range_images\":{},\"image_cells\":{},\
                     \"allocs\":{allocs},\"alloc_bytes\":{bytes}}}",
                    mode.name(),
                    c.packets,
                    c.bad,
                    c.points,
                    c.scans,
                    c.images,
                    c.image_cells
                );
            } else {
                println!(
                    "{:>9} x{threads}: {} packets in {secs:.3} s = {:.0} packets/s, {:.2} M points/s, {} scans, {:.0} range images/s, {:.4} allocs/packet ({} B)",
                    mode.name(),
                    c.packets,
                    c.packets as f64 / secs,
                    c.points as f64 / secs / 1e6,
                    c.scans,
                    c.images as f64 / secs,
                    allocs as f64 / c.packets.max(1) as f64,
                    bytes
                );
            }
        }
    }
}

/// The package directory: cargo's CARGO_MANIFEST_DIR at run time, so a test binary reused from
/// another checkout of the same sources (cargo's fingerprints ignore the path) reads this
/// checkout's fixtures; the compile-time value when run by hand.
#[allow(dead_code)]
fn manifest_dir() -> PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| env!("CARGO_MANIFEST_DIR").into())
}
