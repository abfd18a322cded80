//! Cross-check with the peer decoder velodyne_decoder (Python, C++ core) on every VLP-16
//! pcap we have (and the HDL-32E sample): same scans, same points within 1 mm, same per-point times within 1 µs.
//!
//! Runs when `UGVDATA_PYTHON` names a Python with `velodyne_decoder` (CI installs it from
//! `tests/python/requirements.txt`); otherwise it prints a skip note. The packets are read
//! by our pcap reader and handed to `tests/peer/velodyne_decoder_points.py`, so both sides
//! decode exactly the same payloads.
//!
//! velodyne_decoder's conventions, matched on our side: its built-in VLP-16 calibration adds
//! the manual's vertical offsets to z ([`Calibration::vlp16`]); one rotation rate per packet
//! ([`AzimuthInterpolation::PacketRate`]); ranges 0.1..200 m; a scan ends with the packet
//! whose last block crosses the cut ([`CutGranularity::Packet`]); point `time` is seconds
//! relative to the scan's device stamp, the last packet's device time.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use ugv_algo::lidar::packet::DecoderOptions;
use ugv_algo::lidar::{
    AzimuthInterpolation, Calibration, CutGranularity, Model, PacketDecoder, RangeFilter, Scan,
    ScanAssembler, ScanConfig, TimeBase,
};

struct VdScan {
    device_s: f64,
    points: Vec<([f32; 5], u16)>,
}

fn read_vd(path: &Path) -> (String, Vec<VdScan>) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..8], b"VDPTS1\n\0");
    let u32_at = |o: usize| u32::from_le_bytes(b[o..o + 4].try_into().unwrap()) as usize;
    let f64_at = |o: usize| f64::from_le_bytes(b[o..o + 8].try_into().unwrap());
    let vlen = u32_at(8);
    let version = String::from_utf8(b[12..12 + vlen].to_vec()).unwrap();
    let mut o = 12 + vlen;
    let n = u32_at(o);
    o += 4;
    let mut scans = Vec::with_capacity(n);
    for _ in 0..n {
        let device_s = f64_at(o + 8);
        let np = u32_at(o + 16);
        o += 20;
        let points = (0..np)
            .map(|k| {
                let r = &b[o + k * 24..o + k * 24 + 24];
                let f = |i: usize| f32::from_le_bytes(r[i * 4..i * 4 + 4].try_into().unwrap());
                (
                    [f(0), f(1), f(2), f(3), f(4)],
                    u16::from_le_bytes([r[20], r[21]]),
                )
            })
            .collect();
        o += np * 24;
        scans.push(VdScan { device_s, points });
    }
    assert_eq!(o, b.len());
    (version, scans)
}

fn python() -> Option<PathBuf> {
    let py = std::env::var_os("UGVDATA_PYTHON")?;
    let ok = Command::new(&py)
        .args(["-c", "import velodyne_decoder"])
        .status()
        .is_ok_and(|s| s.success());
    if !ok && std::env::var_os("CI").is_some() {
        panic!("CI: UGVDATA_PYTHON={py:?} has no velodyne_decoder; tests/python/requirements.txt installs it");
    }
    ok.then(|| PathBuf::from(py))
}

fn ours(packets: &[common::Packet], cut: f64, model: Model) -> Vec<Scan> {
    let opts = DecoderOptions {
        range: RangeFilter {
            min_m: 0.1,
            max_m: 200.0,
        },
        azimuths_only: false,
        interpolation: AzimuthInterpolation::PacketRate,
    };
    let dec = PacketDecoder::new(model, Calibration::builtin(model), opts).unwrap();
    let cfg = ScanConfig {
        cut_angle_deg: cut,
        granularity: CutGranularity::Packet,
        time_base: TimeBase::Device,
        // velodyne_decoder only splits scans longer than 0.3 s.
        split_gap_ms: 300.0,
        ..ScanConfig::default()
    };
    let mut asm = ScanAssembler::new(dec, cfg).unwrap();
    let mut scans = Vec::new();
    for p in packets {
        asm.push(&p.data, Some(p.host_ns)).unwrap();
        scans.extend(std::iter::from_fn(|| asm.pop()));
    }
    scans.extend(std::iter::from_fn(|| asm.finish()));
    scans
}

#[test]
fn velodyne_decoder_same_points_and_times() {
    let Some(py) = python() else {
        common::skip("UGVDATA_PYTHON is unset or has no velodyne_decoder");
        return;
    };
    let script = Path::new(&manifest_dir()).join("tests/peer/velodyne_decoder_points.py");
    let mut files: Vec<(PathBuf, Model)> =
        ["velodyne_example.pcap", "velodyne_vlp16.pcap", "my.pcap"]
            .iter()
            .map(|f| (common::fixture(&format!("pcap/{f}")), Model::Vlp16))
            .collect();
    match common::shared("velodyne-pcap/veloview/vlp-16-test-90deg-1-50-frames.pcap") {
        Some(p) => files.push((p, Model::Vlp16)),
        None => common::skip("../shared veloview pcap is absent; compared the fixtures only"),
    }
    // VLP-32C: packets of nebula's VLP-32C bag (FOV limited to 270°..90°).
    let vlp32c = common::shared("ros2-bag/nebula_velodyne/vlp32/1713492677464078412");
    if vlp32c.is_none() {
        common::skip("../shared nebula VLP-32C bag is absent");
    }
    // Mis-named in its repository: an HDL-32E capture.
    match common::shared("velodyne-pcap/rust-lidar-utils/velodyne_vlp32.pcap") {
        Some(p) => files.push((p, Model::Hdl32e)),
        None => common::skip("../shared HDL-32E pcap is absent"),
    }
    let tmp = Path::new(env!("CARGO_TARGET_TMPDIR")).join("velodyne_decoder");
    std::fs::create_dir_all(&tmp).unwrap();
    let (mut worst_mm, mut worst_us, mut total) = (0f64, 0f64, 0usize);
    let mut inputs: Vec<(String, Vec<common::Packet>, Model)> = files
        .iter()
        .map(|(f, m)| {
            let name = f.file_name().unwrap().to_string_lossy().into_owned();
            (name, common::read_pcap(f).0, *m)
        })
        .collect();
    if let Some(bag) = vlp32c {
        let packets = common::read_velodyne_scans(&bag)
            .into_iter()
            .flatten()
            .map(|(host_ns, data)| common::Packet { data, host_ns })
            .collect();
        inputs.push(("nebula-vlp32c-bag".into(), packets, Model::Vlp32c));
    }
    for (name, packets, model) in &inputs {
        let input = tmp.join(format!("{name}.pkt"));
        let mut blob = b"UGVPKT1\n".to_vec();
        for p in packets {
            blob.extend_from_slice(&(p.host_ns as f64 * 1e-9).to_le_bytes());
            blob.extend_from_slice(&p.data);
        }
        std::fs::write(&input, blob).unwrap();
        for cut in [180.0, 0.0] {
            let out = tmp.join(format!("{name}.{cut}.vd"));
            let st = Command::new(&py)
                .arg(&script)
                .arg("--packets")
                .arg(&input)
                .arg("--out")
                .arg(&out)
                .arg("--cut")
                .arg(cut.to_string())
                .arg("--model")
                .arg(match model {
                    Model::Vlp16 => "VLP16",
                    Model::Hdl32e => "HDL32E",
                    Model::Vlp32c => "VLP32C",
                })
                .status()
                .unwrap();
            assert!(st.success(), "{name}: peer script failed");
            let (version, vd) = read_vd(&out);
            assert_eq!(version, "3.1.0");
            let mine = ours(packets, cut, *model);
            assert_eq!(
                mine.len(),
                vd.len(),
                "{name} cut {cut}: scan counts {:?} vs {:?}",
                mine.iter().map(|s| s.meta.points).collect::<Vec<_>>(),
                vd.iter().map(|s| s.points.len()).collect::<Vec<_>>()
            );
            let (mut max_mm, mut max_us) = (0f64, 0f64);
            for (s, (m, v)) in mine.iter().zip(&vd).enumerate() {
                assert_eq!(m.points.len(), v.points.len(), "{name} cut {cut} scan {s}");
                let stamp_err = (m.meta.last_packet_device_ns as f64 * 1e-9 - v.device_s).abs();
                assert!(
                    stamp_err < 1e-6,
                    "{name} scan {s}: device stamp off by {stamp_err} s"
                );
                let p = &m.points;
                for (i, (f, ring)) in v.points.iter().enumerate() {
                    let e = [p.x[i] - f[0], p.y[i] - f[1], p.z[i] - f[2]]
                        .iter()
                        .fold(0f32, |a, d| a.max(d.abs())) as f64;
                    max_mm = max_mm.max(e * 1e3);
                    assert!(e < 1e-3, "{name} cut {cut} scan {s} point {i}: {e} m");
                    assert_eq!(p.ring[i], *ring, "{name} scan {s} point {i}");
                    assert_eq!(p.intensity[i] as f32, f[3], "{name} scan {s} point {i}");
                    let t_vd = v.device_s + f[4] as f64;
                    let dt = (p.time_ns[i] as f64 * 1e-9 - t_vd).abs();
                    max_us = max_us.max(dt * 1e6);
                    assert!(
                        dt < 1e-6,
                        "{name} cut {cut} scan {s} point {i}: time off by {dt} s"
                    );
                }
                total += v.points.len();
            }
            eprintln!(
                "velodyne_decoder {version} {name} cut {cut}: {} scans, max |xyz| {max_mm:.4} mm, max |t| {max_us:.3} µs",
                vd.len()
            );
            worst_mm = worst_mm.max(max_mm);
            worst_us = worst_us.max(max_us);
        }
    }
    eprintln!("velodyne_decoder: {total} points compared, max |xyz| {worst_mm:.4} mm, max |t| {worst_us:.3} µs");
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
