//! `ugvdata evaluate-odometry`: evo's numbers on third-party trajectories, filterpy's EKF,
//! the fusion ranking on simulated campus routes, and clear errors on degenerate input.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};

use crate::schemas::{assert_valid, validator};
use crate::util::{corridor_recipe, corridor_store, read_json, shared, tree, ugv, Cmd, Dir};

fn pipeline() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/campus-odometry.toml")
}

/// The venv's Python when it has evo and filterpy (CI installs them), else `None`.
fn python() -> Option<String> {
    crate::util::peer_python("evo, filterpy, numpy")
}

/// Runs `tests/python/<script>` with `py`, asserts success, echoes and returns its stdout.
fn py_check(py: &str, script: &str, args: &[&OsStr]) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/python")
        .join(script);
    let out = Cmd::new(py).arg(path).args(args).ok().stdout;
    eprintln!("{out}");
    out
}

/// An odometry-only campus drive (simulated) and its ingested store.
fn campus(root: &Path, route: &str, seconds: &str) -> (PathBuf, PathBuf) {
    let sim = root.join(format!("sim-{route}"));
    ugv![
        "simulate",
        "--world",
        "campus",
        "--route",
        route,
        "--seconds",
        seconds,
        "--seed",
        "3",
        "--odometry-only",
        "--out",
        sim
    ]
    .ok();
    let store = root.join(route);
    ugv![
        "ingest",
        sim.join("drive.bag"),
        "--pipeline",
        pipeline(),
        "--out",
        store
    ]
    .ok();
    (sim, store)
}

fn stat(v: &serde_json::Value, path: &[&str]) -> f64 {
    let mut x = v;
    for p in path {
        x = &x[*p];
    }
    x.as_f64().unwrap_or_else(|| panic!("{path:?} in {v}"))
}

/// (name in the reference file, est, ref, format, extra args, RPE key, APE key).
type Case<'a> = (
    &'a str,
    &'a str,
    &'a str,
    &'a str,
    &'a [&'a str],
    &'a str,
    &'a str,
);

#[test]
fn standalone_reproduces_evo_reference_numbers_on_tum_and_kitti() {
    let Some(shared) = shared() else { return };
    let t = shared.join("trajectories");
    let reference = read_json(t.join("REFERENCE_METRICS_evo-1.38.1.json"));
    let v = validator("odometry-metrics.schema.json");
    let cases: [Case; 6] = [
        (
            "fr1_xyz_rgbdslam",
            "freiburg1_xyz-rgbdslam.txt",
            "freiburg1_xyz-groundtruth.txt",
            "tum",
            &["--delta", "1", "--delta-unit", "frames", "--align", "se3"],
            "delta1frames",
            "APE_trans_SE3aligned",
        ),
        (
            "fr1_xyz_rgbdslam",
            "freiburg1_xyz-rgbdslam.txt",
            "freiburg1_xyz-groundtruth.txt",
            "tum",
            &["--delta", "1", "--delta-unit", "m", "--align", "sim3"],
            "delta1.0m",
            "APE_trans_Sim3aligned",
        ),
        (
            "fr2_desk_ORB",
            "fr2_desk_ORB.txt",
            "fr2_desk_groundtruth.txt",
            "tum",
            &[
                "--delta",
                "1",
                "--delta-unit",
                "frames",
                "--align",
                "se3",
                "--allow-duplicate-stamps",
            ],
            "delta1frames",
            "APE_trans_SE3aligned",
        ),
        (
            "fr2_desk_ORB",
            "fr2_desk_ORB.txt",
            "fr2_desk_groundtruth.txt",
            "tum",
            &[
                "--delta",
                "1",
                "--delta-unit",
                "m",
                "--align",
                "sim3",
                "--allow-duplicate-stamps",
            ],
            "delta1.0m",
            "APE_trans_Sim3aligned",
        ),
        (
            "KITTI_00_ORB",
            "KITTI_00_ORB.txt",
            "KITTI_00_gt.txt",
            "kitti",
            &["--delta", "10", "--delta-unit", "m", "--align", "se3"],
            "delta10.0m",
            "APE_trans_SE3aligned",
        ),
        (
            "KITTI_00_SPTAM",
            "KITTI_00_SPTAM.txt",
            "KITTI_00_gt.txt",
            "kitti",
            &["--delta", "1", "--align", "se3"],
            "delta1frames",
            "APE_trans_SE3aligned",
        ),
    ];
    for (name, est, gt, fmt, extra, rpe_key, ape_key) in cases {
        let (e, g) = (t.join(est), t.join(gt));
        let out = ugv![
            "evaluate-odometry",
            "--est",
            e,
            "--ref",
            g,
            "--format",
            fmt,
            "--json"
        ]
        .args(extra)
        .ok()
        .json();
        assert_valid(&v, &out, name);
        let want = &reference["results"][name];
        // The reference file rounds to 6 decimals.
        let check = |ours: &serde_json::Value, theirs: &serde_json::Value, what: &str| {
            for k in ["rmse", "mean", "median", "std", "min", "max"] {
                let (a, b) = (ours[k].as_f64().unwrap(), theirs[k].as_f64().unwrap());
                assert!(
                    (a - b).abs() <= 5.1e-7,
                    "{name} {what} {k}: ugvdata {a}, evo {b}"
                );
            }
            assert_eq!(ours["n"], theirs["n"], "{name} {what} n");
        };
        check(
            &out["rpe"]["trans_m"],
            &want[format!("RPE_trans_{rpe_key}_unaligned")],
            "RPE trans",
        );
        check(
            &out["rpe"]["rot_deg"],
            &want[format!("RPE_rot_deg_{rpe_key}_unaligned")],
            "RPE rot",
        );
        check(&out["ape"]["trans_m"], &want[ape_key], "APE");
        if let Some(n) = want.get("associated(max_diff=0.01s)") {
            assert_eq!(&out["matched"], n, "{name} associated");
        }
    }
}

#[test]
fn standalone_agrees_with_evo_to_1e9_and_kitti_drift_with_the_devkit() {
    let Some(py) = python() else {
        eprintln!("note: UGVDATA_PYTHON is not set; the evo cross-check is skipped");
        return;
    };
    let d = Dir::new();
    let (sim, _) = campus(d.path(), "unseen", "120");
    let p = |f: &str| sim.join(f).display().to_string();
    let mut cases = vec![
        serde_json::json!({"est": p("vo.tum"), "ref": p("gt.tum"), "args": ["--delta", "1", "--delta-unit", "frames", "--align", "se3"]}),
        serde_json::json!({"est": p("wheel.tum"), "ref": p("gt.tum"), "args": ["--delta", "5", "--delta-unit", "m", "--pairs", "all", "--align", "sim3"]}),
        serde_json::json!({"est": p("vo.tum"), "ref": p("gt.tum"), "args": ["--delta", "10", "--delta-unit", "frames", "--sync", "interpolate", "--t-max-diff", "0.05"]}),
    ];
    if let Some(shared) = shared() {
        let t = shared.join("trajectories");
        let q = |f: &str| t.join(f).display().to_string();
        cases.extend([
            serde_json::json!({"est": q("freiburg1_xyz-rgbdslam.txt"), "ref": q("freiburg1_xyz-groundtruth.txt"), "args": ["--delta", "0.5", "--delta-unit", "m", "--pairs", "all"]}),
            serde_json::json!({"est": q("freiburg1_xyz-rgbdslam.txt"), "ref": q("freiburg1_xyz-groundtruth.txt"), "args": ["--delta", "5", "--delta-unit", "frames", "--pairs", "all", "--sync", "interpolate"]}),
            serde_json::json!({"est": q("fr2_desk_ORB.txt"), "ref": q("fr2_desk_groundtruth.txt"), "args": ["--allow-duplicate-stamps", "--delta", "1", "--delta-unit", "frames", "--align", "sim3"]}),
            serde_json::json!({"est": q("KITTI_00_ORB.txt"), "ref": q("KITTI_00_gt.txt"), "format": "kitti", "args": ["--delta", "10", "--delta-unit", "m", "--align", "se3"]}),
            serde_json::json!({"est": q("KITTI_00_SPTAM.txt"), "ref": q("KITTI_00_gt.txt"), "format": "kitti", "args": ["--delta", "100", "--delta-unit", "m", "--pairs", "all", "--align", "sim3"]}),
        ]);
    }
    let f = d.write("cases.json", serde_json::to_string(&cases).unwrap());
    let out = py_check(
        &py,
        "check_evo.py",
        &[OsStr::new(env!("CARGO_BIN_EXE_ugvdata")), f.as_os_str()],
    );
    assert!(
        out.contains(&format!("all {} cases agree with evo", cases.len())),
        "{out}"
    );
}

#[test]
fn degenerate_inputs_get_clear_errors() {
    let d = Dir::new();
    let w = |name: &str, text: &str| d.write(name, text);
    let line = |t: f64, x: f64| format!("{t} {x} 0 0 0 0 0 1\n");
    let gt: String = (0..50)
        .map(|i| line(i as f64 * 0.1, i as f64 * 0.1))
        .collect();
    let far: String = (0..50)
        .map(|i| line(1000.0 + i as f64 * 0.1, i as f64 * 0.1))
        .collect();
    let (g, f) = (w("gt.tum", &gt), w("far.tum", &far));
    let e = ugv!["evaluate-odometry", "--est", f, "--ref", g]
        .code(1)
        .stderr;
    assert!(
        e.contains("no pose of the estimate is within 0.01 s")
            && e.contains("0.000000 … 4.900000")
            && e.contains("1000.000000 … 1004.900000"),
        "{e}"
    );
    // The offset fixes it.
    let out = ugv![
        "evaluate-odometry",
        "--est",
        f,
        "--ref",
        g,
        "--t-offset",
        "-1000",
        "--delta",
        "1",
        "--json"
    ]
    .ok()
    .json();
    assert_eq!(out["matched"], 50);
    assert!(stat(&out, &["rpe", "trans_m", "max"]) < 1e-9);
    let one = w("one.tum", &line(0.0, 0.0));
    let e = ugv!["evaluate-odometry", "--est", one, "--ref", g]
        .code(1)
        .stderr;
    assert!(
        e.contains("evaluation needs at least 2 poses, got 1"),
        "{e}"
    );
    let dup = w(
        "dup.tum",
        &(line(0.0, 0.0) + &line(0.1, 0.1) + &line(0.1, 0.2) + &line(0.2, 0.3)),
    );
    let e = ugv!["evaluate-odometry", "--est", dup, "--ref", g]
        .code(1)
        .stderr;
    assert!(
        e.contains("dup.tum")
            && e.contains("pose 2: stamp 0.1 does not follow 0.1")
            && e.contains("data line 3"),
        "{e}"
    );
    let nan = w("nan.tum", &(line(0.0, 0.0) + "0.1 nan 0 0 0 0 0 1\n"));
    let e = ugv!["evaluate-odometry", "--est", nan, "--ref", g]
        .code(1)
        .stderr;
    assert!(
        e.contains("nan.tum: line 2, field 2: `nan` is not a finite number"),
        "{e}"
    );
    let short = w("short.tum", "0 0 0 0 0 0 1\n");
    let e = ugv!["evaluate-odometry", "--est", short, "--ref", g]
        .code(1)
        .stderr;
    assert!(
        e.contains("line 1: expected 8 numbers (timestamp tx ty tz qx qy qz qw), found 7"),
        "{e}"
    );
    let e = ugv![
        "evaluate-odometry",
        "--est",
        g,
        "--ref",
        g,
        "--delta",
        "100"
    ]
    .code(1)
    .stderr;
    assert!(
        e.contains("delta 100 s produced no pose pairs (the trajectory spans 4.900 s)"),
        "{e}"
    );
    let k1 = w(
        "a.kitti",
        "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 1 0 1 0 0 0 0 1 0\n",
    );
    let k2 = w("b.kitti", "1 0 0 0 0 1 0 0 0 0 1 0\n");
    let e = ugv![
        "evaluate-odometry",
        "--est",
        k1,
        "--ref",
        k2,
        "--format",
        "kitti"
    ]
    .code(1)
    .stderr;
    assert!(
        e.contains("differ in length (1 reference poses, 2 estimated)"),
        "{e}"
    );
    let e = ugv![
        "evaluate-odometry",
        "--est",
        k1,
        "--ref",
        k1,
        "--format",
        "kitti",
        "--delta-unit",
        "s"
    ]
    .code(1)
    .stderr;
    assert!(e.contains("needs timed trajectories"), "{e}");
    ugv!["evaluate-odometry", "--est", g].code(2);
}

#[test]
fn fusion_ranks_easf_first_on_the_unseen_route_and_writes_a_full_report() {
    let d = Dir::new();
    let (sim_t, store_t) = campus(d.path(), "training", "300");
    let (_, store_u) = campus(d.path(), "unseen", "300");
    let rep = d.join("rep");
    let drives = [
        format!("{}@training", store_t.display()),
        format!("{}@unseen", store_u.display()),
    ];
    let labels = sim_t.join("regions.geojson");
    let pipe = pipeline();
    let report_to = |out: &Path| {
        ugv![
            "evaluate-odometry",
            "--pipeline",
            pipe,
            "--drives",
            drives[0],
            drives[1],
            "--labels",
            labels,
            "--out",
            out,
            "--json",
        ]
    };
    let out = report_to(&rep).ok().json();
    let report = read_json(rep.join("report.json"));
    assert_eq!(out, report);
    assert_valid(
        &validator("odometry-report.schema.json"),
        &report,
        "report.json",
    );
    let mean = |route: &str, method: &str, class: Option<&str>| {
        let r = report["routes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["route"] == route)
            .unwrap();
        let m = r["methods"]
            .as_array()
            .unwrap()
            .iter()
            .find(|m| m["method"] == method)
            .unwrap();
        match class {
            None => stat(m, &["rpe_trans_m", "mean"]),
            Some(c) => stat(m, &["per_class", c, "mean"]),
        }
    };
    // The seed's ordering on the unseen (half off-road) route: EASF best, wheel worst.
    let (easf, rigid, vo, wheel) = (
        mean("unseen", "easf", None),
        mean("unseen", "rigid_ekf", None),
        mean("unseen", "vo", None),
        mean("unseen", "wheel", None),
    );
    eprintln!("unseen: easf {easf:.3} rigid {rigid:.3} vo {vo:.3} wheel {wheel:.3}");
    assert!(
        easf < vo && easf < rigid,
        "EASF {easf} vs VO {vo}, rigid {rigid}"
    );
    assert!(wheel > rigid && wheel > vo, "wheel {wheel} should be worst");
    // Off-road the slipping wheels ruin the rigid filter; EASF ignores them there.
    assert!(
        mean("unseen", "easf", Some("off_road")) * 5.0
            < mean("unseen", "rigid_ekf", Some("off_road"))
    );
    // On pavement EASF is the rigid filter (λ industrial = [1, 1]): equal within 5 %.
    for route in ["training", "unseen"] {
        let (a, b) = (
            mean(route, "easf", Some("industrial")),
            mean(route, "rigid_ekf", Some("industrial")),
        );
        assert!(
            (a - b).abs() < 0.05 * b,
            "{route} industrial: easf {a} rigid {b}"
        );
    }
    // Filter bookkeeping: EASF ignored the wheels off-road, rigid never did.
    let drive = |name: &str| {
        report["drives"]
            .as_array()
            .unwrap()
            .iter()
            .find(|d| d["name"] == name)
            .unwrap()
            .clone()
    };
    let u = drive("unseen");
    let method = |m: &str| {
        u["methods"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["method"] == m)
            .unwrap()
            .clone()
    };
    assert_eq!(method("rigid_ekf")["sensors"]["wheel"]["ignored"], 0);
    let ignored = method("easf")["sensors"]["wheel"]["ignored"]
        .as_u64()
        .unwrap();
    let off = stat(&u, &["class_seconds", "off_road"]);
    assert!(
        (ignored as f64 / 50.0 - off).abs() < 0.1 * off,
        "{ignored} wheel updates ignored over {off} s off-road"
    );
    // Files: report, plots (SVG and decodable PNG), TUM per method, auto-labels.
    let md = std::fs::read_to_string(rep.join("report.md")).unwrap();
    assert!(
        md.contains("## Route `unseen`") && md.contains("| easf |"),
        "{md}"
    );
    for f in report["files"].as_array().unwrap() {
        let p = rep.join(f.as_str().unwrap());
        assert!(p.is_file(), "{}", p.display());
        if p.extension().is_some_and(|e| e == "png") {
            let img = image::open(&p).unwrap();
            assert!(img.width() >= 800);
        }
        if p.extension().is_some_and(|e| e == "svg") {
            assert!(std::fs::read_to_string(&p).unwrap().contains("<polyline"));
        }
    }
    // The TUM files re-evaluate to the report's numbers (what evo users would do).
    let again = ugv![
        "evaluate-odometry",
        "--est",
        rep.join("trajectories/unseen/easf.tum"),
        "--ref",
        rep.join("trajectories/unseen/ground_truth.tum"),
        "--align",
        "se3",
        "--json"
    ]
    .ok()
    .json();
    let m = method("easf");
    for k in ["mean", "rmse", "max"] {
        assert!(
            (stat(&again, &["rpe", "trans_m", k]) - stat(&m, &["rpe", "trans_m", k])).abs() < 1e-9,
            "{k}"
        );
        assert!(
            (stat(&again, &["ape", "trans_m", k]) - stat(&m, &["ape", "trans_m", k])).abs() < 1e-6,
            "APE {k}"
        );
    }
    // Auto-labels: 10 s segments, each a class, readable as build-dataset CSV intervals.
    let csv = std::fs::read_to_string(rep.join("autolabels.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.iter().filter(|r| r[3] == "unseen").count(), 29);
    assert!(rows
        .iter()
        .all(|r| ["industrial", "parking_lot", "off_road"].contains(&r[2])));
    let off_share = rows
        .iter()
        .filter(|r| r[3] == "unseen" && r[2] == "off_road")
        .count();
    assert!(off_share >= 5, "{csv}");
    // Deterministic: the same inputs give byte-identical reports.
    let rep2 = d.join("rep2");
    report_to(&rep2).ok().json();
    assert!(tree(&rep) == tree(&rep2));
    // A classifier that is never confident falls back to the default λ: EASF = rigid.
    let pred = d.write("pred.csv", "time_s,class,confidence\n0,off_road,0.0\n");
    let rep3 = d.join("rep3");
    let out3 = ugv![
        "evaluate-odometry",
        "--pipeline",
        pipeline(),
        "--drives",
        &drives[1],
        "--predictions",
        pred,
        "--out",
        rep3,
        "--json"
    ]
    .ok()
    .json();
    let ms = out3["drives"][0]["methods"].as_array().unwrap();
    assert_eq!(
        ms[2]["rpe"], ms[3]["rpe"],
        "easf with zero confidence must equal the rigid EKF"
    );
}

#[test]
fn drive_form_names_what_is_missing() {
    let d = Dir::new();
    let (_, store) = campus(d.path(), "training", "20");
    let bad = d.join("bad.toml");
    let sensor = |role: &str| {
        format!("[[odometry.sensors]]\nname = \"lidar_odom\"\nrole = \"{role}\"\nfields = [false,false,false,false,false,false,true,false,false,false,false,true,false,false,false]\n")
    };
    let stderr_with = |role: &str| {
        std::fs::write(&bad, sensor(role)).unwrap();
        ugv![
            "evaluate-odometry",
            "--pipeline",
            bad,
            "--drives",
            store,
            "--out",
            d.join("r")
        ]
        .code(1)
        .stderr
    };
    let e = stderr_with("gnss");
    assert!(
        e.contains("no `gnss` stream, which sensor `lidar_odom` reads; the drive has:")
            && e.contains("/wheel/odom"),
        "{e}"
    );
    // A role no drive can have is a config error naming the key and the roles there are.
    let e = stderr_with("lidar_odom");
    assert!(
        e.contains("unknown variant `lidar_odom`, expected one of `camera`")
            && e.contains("in `sensors.role`"),
        "{e}"
    );
    assert!(!d.join("r").exists());
    let pred = d.write("p.csv", "1714564780.0,desert,0.9\n");
    let e = ugv![
        "evaluate-odometry",
        "--pipeline",
        pipeline(),
        "--drives",
        store,
        "--predictions",
        pred,
        "--out",
        d.join("r")
    ]
    .code(1)
    .stderr;
    assert!(
        e.contains("p.csv: line 1: class `desert` is not one of industrial, parking_lot, off_road"),
        "{e}"
    );
}

#[test]
fn the_ekf_agrees_with_filterpy() {
    use ugv_algo::odometry::ekf::{Cov, Ekf, State, Update};
    let Some(py) = python() else {
        eprintln!("note: UGVDATA_PYTHON is not set; the filterpy check is skipped");
        return;
    };
    let q = [1e-3, 2e-3, 1e-4, 0.4, 0.3];
    let x0 = State::from([1.0, -2.0, 0.3, 0.5, 0.05]);
    let p0 = Cov::from_diagonal(&State::from([0.1, 0.2, 0.05, 1.0, 0.5]));
    let mut f = Ekf::new(x0, p0, q);
    let mut steps = Vec::new();
    let snap = |f: &Ekf| {
        let p: Vec<Vec<f64>> = (0..5)
            .map(|i| (0..5).map(|j| f.p[(i, j)]).collect())
            .collect();
        (f.x.iter().copied().collect::<Vec<f64>>(), p)
    };
    let mut k = 0u32;
    let mut rnd = || {
        k = k.wrapping_mul(1_103_515_245).wrapping_add(12_345);
        (k >> 8) as f64 / (1u32 << 24) as f64 - 0.5
    };
    for i in 0..300 {
        let dt = 0.02 + 0.01 * (i % 3) as f64;
        f.predict(dt);
        let (x, p) = snap(&f);
        steps.push(serde_json::json!({"predict": dt, "x": x, "P": p}));
        // Alternate twist, pose and full updates, with correlated noise and one wild outlier.
        let (rows, mut z, r): (Vec<usize>, Vec<f64>, Vec<Vec<f64>>) = match i % 3 {
            0 => (
                vec![3, 4],
                vec![1.0 + 0.1 * rnd(), 0.05 + 0.02 * rnd()],
                vec![vec![0.01, 0.001], vec![0.001, 0.004]],
            ),
            1 => (
                vec![0, 1, 2],
                vec![
                    f.x[0] + 0.05 * rnd(),
                    f.x[1] + 0.05 * rnd(),
                    f.x[2] + 0.01 * rnd(),
                ],
                vec![
                    vec![0.02, 0.0, 0.0],
                    vec![0.0, 0.02, 0.0],
                    vec![0.0, 0.0, 0.001],
                ],
            ),
            _ => (vec![4], vec![0.05 + 0.02 * rnd()], vec![vec![0.002]]),
        };
        if i == 150 {
            z[0] += 50.0;
        }
        let m = rows.len();
        let rm = nalgebra::DMatrix::from_fn(m, m, |a, b| r[a][b]);
        let gate = 6.0;
        let u = f.update(&rows, &z, &rm, Some(gate));
        let (accepted, d2) = match u {
            Update::Accepted { d2 } => (true, d2),
            Update::Rejected { d2 } => (false, d2),
            Update::Singular => panic!("singular"),
        };
        if i == 150 {
            assert!(!accepted);
        }
        let (x, p) = snap(&f);
        steps.push(serde_json::json!({"rows": rows, "z": z, "R": r, "accepted": accepted, "d2": d2, "gate": gate, "x": x, "P": p}));
    }
    let d = Dir::new();
    let p0v: Vec<Vec<f64>> = (0..5)
        .map(|i| (0..5).map(|j| p0[(i, j)]).collect())
        .collect();
    let sc = serde_json::json!({"x0": x0.iter().copied().collect::<Vec<f64>>(), "P0": p0v, "q": q, "steps": steps});
    let file = d.write("scenario.json", serde_json::to_string(&sc).unwrap());
    let out = py_check(&py, "check_filterpy.py", &[file.as_os_str()]);
    assert!(out.contains("filterpy agrees on 600 steps"), "{out}");
}

#[test]
fn driving_quality_measures_the_corridor_walls_per_direction() {
    let d = Dir::new();
    let store = corridor_store(d.path(), "drive", "30", "2");
    let recipe = corridor_recipe();
    let rep = d.join("rep");
    let out = ugv![
        "evaluate-odometry",
        "--pipeline",
        recipe,
        "--drives",
        store,
        "--out",
        rep,
        "--json"
    ]
    .ok()
    .json();
    assert_valid(
        &validator("odometry-report.schema.json"),
        &out,
        "report.json",
    );
    let q = &out["drives"][0]["driving_quality"];
    let all = &q["all"];
    let scans = all["scans"].as_u64().unwrap();
    assert!(
        (280..=300).contains(&scans),
        "{scans} scans in 30 s at 10 Hz"
    );
    // The simulated corridor is 2.2 m wide; cans and people only ever make it narrower.
    let width = stat(all, &["left", "mean_m"]) + stat(all, &["right", "mean_m"]);
    assert!((1.8..=2.25).contains(&width), "left + right = {width}");
    for side in ["left", "right"] {
        let v = stat(all, &[side, "variance_m2"]);
        assert!(v > 1e-5 && v < 0.2, "{side} variance {v}");
        assert!(stat(all, &[side, "max_m"]) <= 3.0);
    }
    // The first lap runs one way round; every moving scan has a direction.
    let dirs: u64 = ["counterclockwise", "clockwise", "stopped"]
        .iter()
        .filter_map(|k| q[*k]["scans"].as_u64())
        .sum();
    assert_eq!(dirs, scans);
    let md = std::fs::read_to_string(rep.join("report.md")).unwrap();
    assert!(
        md.contains("Driving quality") && md.contains("| all |"),
        "{md}"
    );
}
