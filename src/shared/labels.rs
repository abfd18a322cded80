//! Labels of a sample: the steering command and the environment class at its time.

use std::path::{Path, PathBuf};

use ugv_algo::align::{Miss, Signal};
use ugv_algo::geo::Polygon;

use super::DataError;
use crate::config::dataset::{EnvironmentConfig, SteeringConfig, SteeringSource, StreamClock};
use crate::store::kind::Kind;
use crate::store::manifest::Stream;
use crate::store::reader::Drive;

/// Steering class names, in order.
pub const STEERING_CLASSES: [&str; 3] = ["left", "straight", "right"];

/// The steering class of a value: negative = left.
pub fn steering_class(v: f64, threshold: f64) -> usize {
    if v < -threshold {
        0
    } else if v > threshold {
        2
    } else {
        1
    }
}

/// A drive's steering signal in [-100, 100].
pub struct Steering {
    signal: Signal,
    cfg: SteeringConfig,
}

impl Steering {
    /// Reads and maps the steering stream of a drive.
    pub fn load(drive: &Drive, stream: &Stream, cfg: &SteeringConfig) -> Result<Self, DataError> {
        let col = match (cfg.source, stream.kind) {
            (SteeringSource::Twist, Kind::Twist | Kind::TwistStamped) => {
                let (lin, ax) = cfg.field.split_once('.').unwrap_or(("angular", "z"));
                format!("{}{}", if lin == "linear" { "v" } else { "w" }, ax)
            }
            (SteeringSource::Scalar | SteeringSource::Pwm, Kind::Scalar) => "value".into(),
            (src, kind) => {
                return Err(DataError::Drive {
                    path: drive.dir.clone(),
                    detail: format!(
                        "steering stream `{}` holds {kind} messages, which source = \"{}\" cannot read (twist: Twist/TwistStamped; scalar, pwm: Float32/Float64)",
                        stream.topic,
                        match src {
                            SteeringSource::Twist => "twist",
                            SteeringSource::Scalar => "scalar",
                            SteeringSource::Pwm => "pwm",
                        }
                    ),
                })
            }
        };
        let f = drive.read_columns(stream, &["log_time_ns", "header_stamp_ns", &col])?;
        let t = f.times(cfg.clock == StreamClock::Header)?;
        let v = f.f64(&col)?;
        let pairs = t
            .into_iter()
            .zip(v)
            .filter(|(_, v)| v.is_finite())
            .map(|(t, raw)| (t, map_value(raw, cfg)))
            .collect();
        Ok(Steering {
            signal: Signal::from_pairs(pairs),
            cfg: cfg.clone(),
        })
    }

    /// The steering value at `t`.
    pub fn at(&self, t: i64) -> Result<f64, Miss> {
        self.signal.at(
            t,
            self.cfg.interpolation,
            (self.cfg.window_ms * 1e6).round() as i64,
        )
    }
}

/// Maps a raw command to [-100, 100] (negative = left).
pub fn map_value(raw: f64, cfg: &SteeringConfig) -> f64 {
    let v = match cfg.source {
        SteeringSource::Twist => raw * cfg.scale,
        SteeringSource::Scalar => raw * cfg.scale + cfg.offset,
        // Pulse width: 1.5 ms neutral, 1.0 / 2.0 ms full lock.
        SteeringSource::Pwm => (raw - cfg.pwm_center_ms) / cfg.pwm_half_range_ms * 100.0,
    };
    // `+ 0.0` turns the -0.0 of an inverted zero into 0.0 (JSON and tests print "-0").
    let v = if cfg.invert { -v + 0.0 } else { v };
    v.clamp(-100.0, 100.0)
}

/// Environment regions: polygons with a class index, first match wins.
pub struct Regions {
    polygons: Vec<(Polygon, usize)>,
    /// The file's sha256, recorded in the manifest.
    pub sha256: String,
}

/// A label file's bytes and sha256 (the manifest records which labels a dataset used).
fn read_hashed(path: &Path) -> Result<(Vec<u8>, String), DataError> {
    let bytes = std::fs::read(path).map_err(|source| DataError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let sha256 = crate::hash::sha256_hex(&bytes);
    Ok((bytes, sha256))
}

fn gj_err(path: &Path, what: impl Into<String>) -> DataError {
    DataError::Labels {
        path: path.to_path_buf(),
        detail: what.into(),
    }
}

fn ring_of(v: &serde_json::Value) -> Option<Vec<(f64, f64)>> {
    v.as_array()?
        .iter()
        .map(|p| Some((p.get(0)?.as_f64()?, p.get(1)?.as_f64()?)))
        .collect()
}

fn polygon_of(v: &serde_json::Value) -> Option<Polygon> {
    let rings = v.as_array()?;
    let mut it = rings.iter();
    let outer = ring_of(it.next()?)?;
    let holes = it.map(ring_of).collect::<Option<Vec<_>>>()?;
    Some(Polygon { outer, holes })
}

impl Regions {
    /// Loads GeoJSON regions in the ground-truth (map) frame: a feature's
    /// `properties.map_polygon` (metres) when present, else its WGS84 geometry projected
    /// about the collection's `"ugvdata:map_origin"` (lat, lon).
    pub fn load(path: &Path, cfg: &EnvironmentConfig) -> Result<Self, DataError> {
        let (bytes, sha256) = read_hashed(path)?;
        let doc: serde_json::Value =
            serde_json::from_slice(&bytes).map_err(|e| gj_err(path, format!("not JSON: {e}")))?;
        let features = doc
            .get("features")
            .and_then(|f| f.as_array())
            .ok_or_else(|| {
                gj_err(
                    path,
                    "not a GeoJSON FeatureCollection (no `features` array)",
                )
            })?;
        let origin = doc
            .get("ugvdata:map_origin")
            .and_then(|o| Some((o.get("lat")?.as_f64()?, o.get("lon")?.as_f64()?)));
        let mut polygons = Vec::new();
        for (i, f) in features.iter().enumerate() {
            // Only areas are regions; routes (LineString) and points may share the file.
            let gtype = f
                .get("geometry")
                .and_then(|g| g.get("type"))
                .and_then(|t| t.as_str());
            if !matches!(gtype, Some("Polygon" | "MultiPolygon")) {
                continue;
            }
            let props = f.get("properties");
            let class = props
                .and_then(|p| p.get(&cfg.property))
                .and_then(|c| c.as_str())
                .ok_or_else(|| {
                    gj_err(
                        path,
                        format!("feature {i}: no string property `{}`", cfg.property),
                    )
                })?;
            let Some(ci) = cfg.classes.iter().position(|c| c == class) else {
                return Err(gj_err(
                    path,
                    format!(
                        "feature {i}: class `{class}` is not in [dataset.environment] classes ({})",
                        cfg.classes.join(", ")
                    ),
                ));
            };
            if let Some(mp) = props.and_then(|p| p.get("map_polygon")) {
                let p = polygon_of(mp)
                    .or_else(|| {
                        ring_of(mp).map(|outer| Polygon {
                            outer,
                            holes: vec![],
                        })
                    })
                    .ok_or_else(|| gj_err(path, format!("feature {i}: bad map_polygon")))?;
                polygons.push((p, ci));
                continue;
            }
            let g = f
                .get("geometry")
                .ok_or_else(|| gj_err(path, format!("feature {i}: no geometry")))?;
            let Some((lat0, lon0)) = origin else {
                return Err(gj_err(
                    path,
                    format!("feature {i}: WGS84 geometry needs \"ugvdata:map_origin\": {{\"lat\", \"lon\"}} (or properties.map_polygon in map metres)"),
                ));
            };
            let k = 111_320.0;
            let project = |p: Polygon| {
                let f = |(lon, lat): (f64, f64)| {
                    ((lon - lon0) * k * lat0.to_radians().cos(), (lat - lat0) * k)
                };
                Polygon {
                    outer: p.outer.into_iter().map(f).collect(),
                    holes: p
                        .holes
                        .into_iter()
                        .map(|h| h.into_iter().map(f).collect())
                        .collect(),
                }
            };
            let coords = g.get("coordinates");
            match g.get("type").and_then(|t| t.as_str()) {
                Some("Polygon") => {
                    let p = coords
                        .and_then(polygon_of)
                        .ok_or_else(|| gj_err(path, format!("feature {i}: bad Polygon")))?;
                    polygons.push((project(p), ci));
                }
                Some("MultiPolygon") => {
                    for pc in coords.and_then(|c| c.as_array()).into_iter().flatten() {
                        let p = polygon_of(pc).ok_or_else(|| {
                            gj_err(path, format!("feature {i}: bad MultiPolygon"))
                        })?;
                        polygons.push((project(p), ci));
                    }
                }
                other => {
                    return Err(gj_err(
                        path,
                        format!(
                            "feature {i}: geometry {other:?}, expected Polygon or MultiPolygon"
                        ),
                    ))
                }
            }
        }
        if polygons.is_empty() {
            return Err(gj_err(path, "no regions"));
        }
        Ok(Regions { polygons, sha256 })
    }

    /// The class index at a map position.
    pub fn class_at(&self, x: f64, y: f64) -> Option<usize> {
        self.polygons
            .iter()
            .find(|(p, _)| p.contains(x, y))
            .map(|(_, c)| *c)
    }
}

/// Labelled time intervals from a CSV (`start_s,end_s,class[,drive]`, Unix seconds).
pub struct Intervals {
    rows: Vec<(i64, i64, usize, Option<String>)>,
    /// The file's sha256.
    pub sha256: String,
}

impl Intervals {
    /// Loads the CSV; a header line is recognised by a non-numeric first field.
    pub fn load(path: &Path, cfg: &EnvironmentConfig) -> Result<Self, DataError> {
        let (bytes, sha256) = read_hashed(path)?;
        let text = String::from_utf8(bytes).map_err(|_| gj_err(path, "not UTF-8 text"))?;
        let mut rows = Vec::new();
        for (n, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let f: Vec<&str> = line.split(',').map(|s| s.trim()).collect();
            let line_no = n + 1;
            let start = f[0].parse::<f64>();
            if start.is_err() && rows.is_empty() && n == 0 {
                continue; // header
            }
            if f.len() < 3 {
                return Err(gj_err(
                    path,
                    format!("line {line_no}: expected start_s,end_s,class[,drive]"),
                ));
            }
            let num = |s: &str, what: &str| {
                s.parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| {
                        gj_err(
                            path,
                            format!("line {line_no}: {what} `{s}` is not a number of seconds"),
                        )
                    })
            };
            let (a, b) = (num(f[0], "start")?, num(f[1], "end")?);
            if b < a {
                return Err(gj_err(path, format!("line {line_no}: end before start")));
            }
            let ci = cfg.classes.iter().position(|c| c == f[2]).ok_or_else(|| {
                gj_err(
                    path,
                    format!(
                        "line {line_no}: class `{}` is not one of {}",
                        f[2],
                        cfg.classes.join(", ")
                    ),
                )
            })?;
            let drive = f.get(3).filter(|d| !d.is_empty()).map(|d| d.to_string());
            rows.push((
                (a * 1e9).round() as i64,
                (b * 1e9).round() as i64,
                ci,
                drive,
            ));
        }
        if rows.is_empty() {
            return Err(gj_err(path, "no intervals"));
        }
        Ok(Intervals { rows, sha256 })
    }

    /// The class of drive `drive` at `t` (first matching interval, end exclusive).
    pub fn class_at(&self, drive: &str, t: i64) -> Option<usize> {
        self.rows
            .iter()
            .find(|(a, b, _, d)| t >= *a && t < *b && d.as_deref().is_none_or(|d| d == drive))
            .map(|r| r.2)
    }
}

/// One prediction: time (ns), class index, confidence in [0, 1].
pub type Prediction = (i64, usize, f64);

/// Per-frame classifier predictions from a CSV (`time_s,class[,confidence[,drive]]`, header
/// optional; what `ugvdata classify` writes): at a time, the latest prediction at or before it
/// holds, and before a drive's first prediction there is none.
pub struct Predictions {
    /// Rows naming a drive, per drive, by time.
    by_drive: std::collections::BTreeMap<String, Vec<Prediction>>,
    /// Rows without a drive (they apply to every drive), by time.
    any: Vec<Prediction>,
    /// The file.
    pub path: PathBuf,
    /// The file's sha256.
    pub sha256: String,
}

impl Predictions {
    /// Loads the CSV; classes must be among `classes`, confidences in [0, 1] (1 when absent).
    pub fn load(path: &Path, classes: &[String]) -> Result<Self, DataError> {
        let (bytes, sha256) = read_hashed(path)?;
        let text = String::from_utf8(bytes).map_err(|_| gj_err(path, "not UTF-8 text"))?;
        Self::parse(&text, path, sha256, classes)
    }

    /// Parses the CSV's text (`path` and `sha256` are what errors and the manifest name).
    pub fn parse(
        text: &str,
        path: &Path,
        sha256: String,
        classes: &[String],
    ) -> Result<Self, DataError> {
        let bad = |line: usize, d: String| gj_err(path, format!("line {line}: {d}"));
        let mut p = Predictions {
            by_drive: Default::default(),
            any: Vec::new(),
            path: path.to_path_buf(),
            sha256,
        };
        let mut first = true;
        for (n, l) in text.lines().enumerate() {
            let l = l.trim();
            if l.is_empty() || l.starts_with('#') {
                continue;
            }
            let header = std::mem::take(&mut first);
            let f: Vec<&str> = l.split(',').map(str::trim).collect();
            let t = match f[0].parse::<f64>() {
                Ok(t) if t.is_finite() => t,
                _ if header => continue,
                _ => {
                    return Err(bad(
                        n + 1,
                        format!("time `{}` is not a number of seconds", f[0]),
                    ))
                }
            };
            let Some(class) = f.get(1) else {
                return Err(bad(
                    n + 1,
                    "expected time_s,class[,confidence[,drive]]".into(),
                ));
            };
            let c = classes.iter().position(|c| c == class).ok_or_else(|| {
                bad(
                    n + 1,
                    format!("class `{class}` is not one of {}", classes.join(", ")),
                )
            })?;
            let conf = match f.get(2).filter(|s| !s.is_empty()) {
                None => 1.0,
                Some(s) => match s.parse::<f64>() {
                    Ok(v) if (0.0..=1.0).contains(&v) => v,
                    _ => {
                        return Err(bad(
                            n + 1,
                            format!("confidence `{s}` is not a number in [0, 1]"),
                        ))
                    }
                },
            };
            let row = ((t * 1e9).round() as i64, c, conf);
            match f.get(3).filter(|d| !d.is_empty()) {
                Some(d) => p.by_drive.entry(d.to_string()).or_default().push(row),
                None => p.any.push(row),
            }
        }
        if p.any.is_empty() && p.by_drive.is_empty() {
            return Err(gj_err(path, "no predictions"));
        }
        // Stable: rows at the same time keep the file's order, and the last one holds.
        p.any.sort_by_key(|r| r.0);
        for v in p.by_drive.values_mut() {
            v.sort_by_key(|r| r.0);
        }
        Ok(p)
    }

    /// Whether any row applies to `drive`.
    pub fn covers(&self, drive: &str) -> bool {
        !self.any.is_empty() || self.by_drive.contains_key(drive)
    }

    /// An error unless some row applies to `drive` (a file made for other drives).
    pub fn check_covers(&self, drive: &str) -> Result<(), DataError> {
        if self.covers(drive) {
            return Ok(());
        }
        Err(gj_err(
            &self.path,
            format!(
                "no predictions for drive `{drive}` (the file names {})",
                self.drives().join(", ")
            ),
        ))
    }

    /// The drives the file names.
    pub fn drives(&self) -> Vec<&str> {
        self.by_drive.keys().map(|s| s.as_str()).collect()
    }

    /// Every prediction for `drive` (its own rows and the drive-less ones), by time.
    pub fn of_drive(&self, drive: &str) -> Vec<Prediction> {
        let mut v: Vec<Prediction> = self.any.clone();
        v.extend(self.by_drive.get(drive).into_iter().flatten().copied());
        v.sort_by_key(|r| r.0);
        v
    }

    /// The class and confidence holding for `drive` at `t`: the latest prediction at or before it.
    pub fn at(&self, drive: &str, t: i64) -> Option<(usize, f64)> {
        let latest = |v: &[Prediction]| {
            let k = v.partition_point(|r| r.0 <= t);
            k.checked_sub(1).map(|k| v[k])
        };
        let own = self.by_drive.get(drive).and_then(|v| latest(v));
        // A drive's own row wins a tie with a drive-less one at the same time.
        match (own, latest(&self.any)) {
            (Some(a), Some(b)) if b.0 > a.0 => Some((b.1, b.2)),
            (Some(a), _) => Some((a.1, a.2)),
            (None, b) => b.map(|b| (b.1, b.2)),
        }
    }
}

/// A ground-truth track (x, y over time) for region lookups.
pub struct Track {
    t: Vec<i64>,
    x: Vec<f64>,
    y: Vec<f64>,
    max_gap_ns: i64,
}

impl Track {
    /// Reads positions of a pose/odometry stream (header clock).
    pub fn load(
        drive: &Drive,
        stream: &Stream,
        cfg: &EnvironmentConfig,
    ) -> Result<Self, DataError> {
        let f = drive.read_columns(stream, &["log_time_ns", "header_stamp_ns", "x", "y"])?;
        let t = f.times(true)?;
        let (x, y) = (f.f64("x")?, f.f64("y")?);
        let mut idx: Vec<usize> = (0..t.len()).collect();
        idx.sort_by_key(|&i| t[i]);
        Ok(Track {
            t: idx.iter().map(|&i| t[i]).collect(),
            x: idx.iter().map(|&i| x[i]).collect(),
            y: idx.iter().map(|&i| y[i]).collect(),
            max_gap_ns: (cfg.max_pose_gap_ms * 1e6).round() as i64,
        })
    }

    /// The position at `t`, interpolated between the poses either side; `None` further than
    /// the allowed gap from any pose.
    pub fn at(&self, t: i64) -> Option<(f64, f64)> {
        let a = self.t.partition_point(|&x| x <= t);
        let b = a.checked_sub(1);
        match (b, self.t.get(a)) {
            (Some(b), Some(&ta))
                if t - self.t[b] <= self.max_gap_ns && ta - t <= self.max_gap_ns =>
            {
                let w = (t - self.t[b]) as f64 / (ta - self.t[b]).max(1) as f64;
                Some((
                    self.x[b] + (self.x[a] - self.x[b]) * w,
                    self.y[b] + (self.y[a] - self.y[b]) * w,
                ))
            }
            (Some(b), _) if t - self.t[b] <= self.max_gap_ns => Some((self.x[b], self.y[b])),
            (_, Some(&ta)) if ta - t <= self.max_gap_ns => Some((self.x[a], self.y[a])),
            _ => None,
        }
    }
}

/// Resolves a label file path: as given on the command line, else relative to the pipeline.
pub fn label_path(cli: Option<&Path>, cfg: Option<&str>, pipeline: &Path) -> Option<PathBuf> {
    cli.map(Path::to_path_buf).or_else(|| {
        cfg.map(|c| {
            let p = Path::new(c);
            if p.is_absolute() {
                p.to_path_buf()
            } else {
                pipeline.parent().unwrap_or(Path::new(".")).join(p)
            }
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steering_mapping() {
        let mut c = SteeringConfig::default();
        assert_eq!(map_value(0.3, &c), 30.0);
        assert_eq!(map_value(-2.0, &c), -100.0);
        c.invert = true;
        assert_eq!(map_value(0.3, &c), -30.0);
        c.invert = false;
        c.source = SteeringSource::Pwm;
        assert_eq!(map_value(1.5, &c), 0.0);
        assert_eq!(map_value(1.0, &c), -100.0);
        assert_eq!(map_value(1.75, &c), 50.0);
        assert_eq!(steering_class(-10.5, 10.0), 0);
        assert_eq!(steering_class(10.0, 10.0), 1);
        assert_eq!(steering_class(12.0, 10.0), 2);
    }

    #[test]
    fn classifier_predictions_hold_until_the_next_one() {
        let d = std::env::temp_dir().join(format!("ugv-pred-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join("p.csv");
        std::fs::write(
            &p,
            "time_s,class,confidence,drive\n# written by ugvdata classify\n\
             10.0,industrial,0.9,a\n12.5,off_road,0.6,a\n11.0,parking_lot,1,b\n20,off_road,,\n",
        )
        .unwrap();
        let classes: Vec<String> = ["industrial", "parking_lot", "off_road"]
            .map(String::from)
            .to_vec();
        let pr = Predictions::load(&p, &classes).unwrap();
        let s = 1_000_000_000i64;
        assert_eq!(pr.at("a", 9 * s), None);
        assert_eq!(pr.at("a", 10 * s), Some((0, 0.9)));
        assert_eq!(pr.at("a", 12 * s), Some((0, 0.9)));
        assert_eq!(pr.at("a", 13 * s), Some((2, 0.6)));
        assert_eq!(pr.at("b", 12 * s), Some((1, 1.0)));
        // The drive-less row at 20 s applies to every drive, and from then on.
        assert_eq!(pr.at("a", 21 * s), Some((2, 1.0)));
        assert_eq!(pr.at("zz", 19 * s), None);
        assert_eq!(pr.at("zz", 20 * s), Some((2, 1.0)));
        assert_eq!(pr.of_drive("a").len(), 3);
        assert_eq!(pr.drives(), ["a", "b"]);
        std::fs::write(&p, "time_s,class\n1.0,desert\n").unwrap();
        let e = Predictions::load(&p, &classes).err().unwrap().to_string();
        assert!(e.contains("line 2") && e.contains("desert"), "{e}");
        std::fs::write(&p, "time_s,class\n1.0,off_road,2\n").unwrap();
        let e = Predictions::load(&p, &classes).err().unwrap().to_string();
        assert!(e.contains("confidence `2`"), "{e}");
        std::fs::write(&p, "time_s,class\nsoon,off_road\n").unwrap();
        let e = Predictions::load(&p, &classes).err().unwrap().to_string();
        assert!(e.contains("line 2") && e.contains("`soon`"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn csv_intervals() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("i.csv");
        std::fs::write(
            &p,
            "start_s,end_s,class,drive\n10,20,parking_lot,\n20,30.5,off_road,b\n",
        )
        .unwrap();
        let cfg = EnvironmentConfig::default();
        let iv = Intervals::load(&p, &cfg).unwrap();
        assert_eq!(iv.class_at("a", 15_000_000_000), Some(1));
        assert_eq!(iv.class_at("a", 25_000_000_000), None);
        assert_eq!(iv.class_at("b", 25_000_000_000), Some(2));
        assert_eq!(iv.class_at("b", 30_500_000_000), None);
        std::fs::write(&p, "1,2,forest\n").unwrap();
        let e = Intervals::load(&p, &cfg).err().unwrap().to_string();
        assert!(
            e.contains("line 1") && e.contains("forest") && e.contains("off_road"),
            "{e}"
        );
    }

    fn scene_classes() -> Vec<String> {
        ["industrial", "parking_lot", "off_road"]
            .map(String::from)
            .to_vec()
    }

    proptest::proptest! {
        /// Any text: predictions or an error naming the file, never a panic.
        #[test]
        fn predictions_parser_never_panics(text in "(\\PC{0,12}[,\n]){0,40}") {
            let _ = Predictions::parse(&text, Path::new("p.csv"), String::new(), &scene_classes());
        }

        /// Rows written in any order read back as "the latest at or before": checked against
        /// a linear scan at every row's time and between rows.
        #[test]
        fn predictions_hold_the_latest_row(rows in proptest::collection::vec((0i64..50_000, 0usize..3, 0u8..3), 1..40)) {
            let classes = scene_classes();
            let drives = ["a", "b", ""];
            let mut text = String::from("time_s,class,confidence,drive\n");
            for (ms, c, d) in &rows {
                text += &format!("{}.{:03},{},0.5,{}\n", ms / 1000, ms % 1000, classes[*c], drives[*d as usize]);
            }
            let p = Predictions::parse(&text, Path::new("p.csv"), String::new(), &classes).unwrap();
            for drive in ["a", "b", "c"] {
                for (ms, _, _) in &rows {
                    for t in [ms * 1_000_000, ms * 1_000_000 + 500_000] {
                        // The reference: among the rows of this drive or of none, the latest
                        // at or before t; at equal times the drive's own row, then the last.
                        let want = rows
                            .iter()
                            .enumerate()
                            .filter(|(_, r)| (drives[r.2 as usize] == drive || r.2 == 2) && r.0 * 1_000_000 <= t)
                            .max_by_key(|(i, r)| (r.0, r.2 != 2, *i))
                            .map(|(_, r)| (r.1, 0.5));
                        proptest::prop_assert_eq!(p.at(drive, t), want, "{} at {}", drive, t);
                    }
                }
            }
        }
    }
}
