//! The `[odometry]` section of a pipeline: how methods are scored, the EKF, its sensors in
//! robot_localization's style, and the sensor configuration λ per environment class.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use ugv_algo::odometry::fusion::{FilterConfig, SensorConfig, FIELDS};
use ugv_algo::traj::metrics::{DeltaUnit, PairRule};

use crate::config::dataset::EnvironmentConfig;
use crate::config::{Role, SectionError};

/// `[odometry]`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct OdometryConfig {
    /// RPE delta.
    pub delta: f64,
    /// `s`, `m` or `frames`.
    pub delta_unit: String,
    /// Every start pose (Burgard: all pairs Δ apart) or consecutive pairs.
    pub all_pairs: bool,
    /// Tolerance of metre and second deltas, relative to the delta.
    pub rel_tol: f64,
    /// Association tolerance with the ground truth (ms).
    pub t_max_diff_ms: f64,
    /// `nearest` or `interpolate`.
    pub association: String,
    /// Role of the ground-truth stream.
    pub reference: Role,
    /// The EKF.
    pub filter: FilterSection,
    /// Odometry sources, in λ order.
    pub sensors: Vec<SensorSection>,
    /// Environment labels (as `[dataset.environment]`).
    pub environment: EnvironmentConfig,
    /// λ per class (and `default` for unlabelled times), one α per sensor.
    pub configurations: BTreeMap<String, Vec<f64>>,
    /// Per-segment choice of the best configuration against ground truth.
    pub autolabel: AutolabelSection,
    /// Wall-distance variance from the LiDAR (the steering study's score).
    pub driving_quality: QualityConfig,
}

/// `[odometry.driving_quality]`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct QualityConfig {
    /// Compute it (needs a `lidar` stream).
    pub enabled: bool,
    /// Points with forward coordinate in this band (m, sensor frame) count as beside the vehicle.
    pub x_band_m: [f64; 2],
    /// Height band (m, sensor frame): above the floor, below the ceiling.
    pub z_band_m: [f64; 2],
    /// Closer returns are the vehicle itself.
    pub min_range_m: f64,
    /// Only scans that cover a full revolution.
    pub complete_scans_only: bool,
    /// No wall on a side whose nearest point is further (an open door, a junction).
    pub max_wall_m: f64,
    /// Window (s) over which the swept area decides the direction of travel around the route.
    pub direction_window_s: f64,
}

impl Default for QualityConfig {
    fn default() -> Self {
        QualityConfig {
            enabled: false,
            x_band_m: [-0.5, 0.5],
            z_band_m: [-0.5, 1.0],
            min_range_m: 0.3,
            complete_scans_only: true,
            max_wall_m: 3.0,
            direction_window_s: 60.0,
        }
    }
}

/// `[odometry.filter]`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct FilterSection {
    /// `planar` (x, y, yaw, v, ω).
    pub mode: String,
    /// Process noise density per state (variance per second).
    pub process_noise: [f64; 5],
    /// Initial covariance diagonal.
    pub initial_cov: [f64; 5],
}

/// `[[odometry.sensors]]`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SensorSection {
    /// Name used in λ, reports and file names.
    pub name: String,
    /// Drive-store role of the Odometry stream.
    pub role: Role,
    /// robot_localization's 15 booleans: x y z roll pitch yaw vx vy vz vroll vpitch vyaw ax ay az.
    pub fields: Vec<bool>,
    /// Successive poses become velocities.
    #[serde(default)]
    pub differential: bool,
    /// Mahalanobis gate in standard deviations.
    #[serde(default)]
    pub gate: Option<f64>,
}

/// `[odometry.autolabel]`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct AutolabelSection {
    /// Write `autolabels.csv`.
    pub enabled: bool,
    /// Segment length (s).
    pub segment_s: f64,
}

impl Default for AutolabelSection {
    fn default() -> Self {
        AutolabelSection {
            enabled: true,
            segment_s: 10.0,
        }
    }
}

impl Default for FilterSection {
    fn default() -> Self {
        FilterSection {
            mode: "planar".into(),
            process_noise: [1e-4, 1e-4, 1e-4, 0.5, 0.5],
            initial_cov: [1e-6, 1e-6, 1e-6, 1.0, 1.0],
        }
    }
}

fn twist_fields() -> Vec<bool> {
    FIELDS.iter().map(|f| *f == "vx" || *f == "vyaw").collect()
}

impl Default for OdometryConfig {
    fn default() -> Self {
        OdometryConfig {
            delta: 10.0,
            delta_unit: "s".into(),
            all_pairs: true,
            rel_tol: 0.1,
            t_max_diff_ms: 10.0,
            association: "nearest".into(),
            reference: Role::GroundTruth,
            filter: FilterSection::default(),
            sensors: vec![
                SensorSection {
                    name: "wheel".into(),
                    role: Role::WheelOdom,
                    fields: twist_fields(),
                    differential: false,
                    gate: None,
                },
                SensorSection {
                    name: "vo".into(),
                    role: Role::VisualOdom,
                    fields: twist_fields(),
                    differential: false,
                    gate: None,
                },
            ],
            environment: EnvironmentConfig::default(),
            configurations: BTreeMap::new(),
            autolabel: AutolabelSection::default(),
            driving_quality: Default::default(),
        }
    }
}

impl OdometryConfig {
    /// Parses and checks `[odometry]`; errors name the key and what is allowed.
    pub fn from_value(v: Option<&toml::Value>) -> Result<Self, SectionError> {
        let cfg: OdometryConfig = match v {
            None => OdometryConfig::default(),
            Some(v) => OdometryConfig::deserialize(v.clone())
                .map_err(|e| SectionError::syntax("odometry", e))?,
        };
        cfg.check()?;
        Ok(cfg)
    }

    fn check(&self) -> Result<(), SectionError> {
        let bad = |key: &str, what: &str| Err(SectionError::value("odometry", key, what));
        if !(self.delta > 0.0 && self.delta.is_finite()) {
            return bad("delta", "a number > 0");
        }
        if !matches!(self.delta_unit.as_str(), "s" | "m" | "frames") {
            return bad("delta_unit", "one of \"s\", \"m\", \"frames\"");
        }
        if !matches!(self.association.as_str(), "nearest" | "interpolate") {
            return bad("association", "one of \"nearest\", \"interpolate\"");
        }
        if !(self.t_max_diff_ms >= 0.0 && self.t_max_diff_ms.is_finite()) {
            return bad("t_max_diff_ms", "a number ≥ 0");
        }
        if self.filter.mode != "planar" {
            return bad(
                "filter.mode",
                "\"planar\" (x, y, yaw, v, ω); a 3-D filter is not built yet",
            );
        }
        if self
            .filter
            .process_noise
            .iter()
            .chain(&self.filter.initial_cov)
            .any(|v| !(*v >= 0.0 && v.is_finite()))
        {
            return bad("filter.process_noise/initial_cov", "five numbers ≥ 0");
        }
        if self.sensors.is_empty() {
            return bad("sensors", "at least one [[odometry.sensors]]");
        }
        let mut names: Vec<&str> = Vec::new();
        for s in &self.sensors {
            if s.fields.len() != 15 {
                return Err(SectionError::value(
                    "odometry",
                    format!("sensors `{}`.fields", s.name),
                    format!("15 booleans ({}), got {}", FIELDS.join(" "), s.fields.len()),
                ));
            }
            if names.contains(&s.name.as_str()) {
                return bad("sensors", &format!("name `{}` appears twice", s.name));
            }
            if s.gate.is_some_and(|g| g.is_nan() || g <= 0.0) {
                return bad("sensors.gate", "a number of standard deviations > 0");
            }
            names.push(&s.name);
            // A dry run of the replay with no measurements: what the filter rejects in the
            // settings (not the data) surfaces here, before any drive is read.
            match ugv_algo::odometry::fusion::replay(
                &[(self.sensor_config(s), &[])],
                &self.filter_config(),
                [0.0; 3],
                |_, _| 1.0,
            ) {
                Ok(_) | Err(ugv_algo::odometry::fusion::FusionError::Empty) => {}
                Err(e) => {
                    return Err(SectionError::Rejected {
                        section: "odometry",
                        source: Box::new(e),
                    })
                }
            }
        }
        for (class, l) in &self.configurations {
            if class != "default" && !self.environment.classes.contains(class) {
                return Err(SectionError::value(
                    "odometry.configurations",
                    format!("`{class}`"),
                    format!(
                        "not one of the classes {} (or `default`)",
                        self.environment.classes.join(", ")
                    ),
                ));
            }
            if l.len() != self.sensors.len() || l.iter().any(|a| !(0.0..=1.0).contains(a)) {
                return Err(SectionError::value(
                    "odometry.configurations",
                    format!("`{class}`"),
                    format!(
                        "λ needs one α in [0, 1] per sensor ({}), got {:?}",
                        names.join(", "),
                        l
                    ),
                ));
            }
        }
        let q = &self.driving_quality;
        if !(q.x_band_m[0] < q.x_band_m[1]
            && q.z_band_m[0] < q.z_band_m[1]
            && q.min_range_m >= 0.0
            && q.max_wall_m > 0.0)
        {
            return bad(
                "driving_quality",
                "x_band_m and z_band_m as [low, high] with low < high, min_range_m ≥ 0",
            );
        }
        if !(self.autolabel.segment_s > 0.0 && self.autolabel.segment_s.is_finite()) {
            return bad("autolabel.segment_s", "a number > 0");
        }
        Ok(())
    }

    /// One sensor as the replay takes it; `check` has made sure `fields` has 15 entries.
    fn sensor_config(&self, s: &SensorSection) -> SensorConfig {
        let mut f = [false; 15];
        f.copy_from_slice(&s.fields);
        SensorConfig {
            name: s.name.clone(),
            fields: f,
            differential: s.differential,
            gate: s.gate,
        }
    }

    /// The sensors as the fusion replay takes them.
    pub fn sensor_configs(&self) -> Vec<SensorConfig> {
        self.sensors.iter().map(|s| self.sensor_config(s)).collect()
    }

    /// The filter settings.
    pub fn filter_config(&self) -> FilterConfig {
        FilterConfig {
            process_noise: self.filter.process_noise,
            initial_cov: self.filter.initial_cov,
        }
    }

    /// The RPE pair rule.
    pub fn pair_rule(&self) -> PairRule {
        let unit = match self.delta_unit.as_str() {
            "m" => DeltaUnit::Meters,
            "frames" => DeltaUnit::Frames,
            _ => DeltaUnit::Seconds,
        };
        PairRule {
            delta: self.delta,
            unit,
            all_pairs: self.all_pairs,
            rel_tol: self.rel_tol,
        }
    }

    /// λ for unlabelled times: `default`, else all ones (rigid).
    pub fn default_lambda(&self) -> Vec<f64> {
        self.configurations
            .get("default")
            .cloned()
            .unwrap_or_else(|| vec![1.0; self.sensors.len()])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<OdometryConfig, String> {
        let v: toml::Value = toml::from_str(text).unwrap();
        OdometryConfig::from_value(v.get("odometry")).map_err(|e| e.to_string())
    }

    #[test]
    fn defaults_fuse_wheel_and_vo_twists_over_10_s() {
        let c = parse("").unwrap();
        assert_eq!(c.sensors.len(), 2);
        assert_eq!(
            c.pair_rule(),
            PairRule {
                delta: 10.0,
                unit: DeltaUnit::Seconds,
                all_pairs: true,
                rel_tol: 0.1
            }
        );
        assert_eq!(c.default_lambda(), vec![1.0, 1.0]);
    }

    #[test]
    fn bad_values_name_the_key() {
        let e = parse("[odometry]\ndelta_unit = \"hours\"").unwrap_err();
        assert!(e.contains("delta_unit") && e.contains("\"frames\""), "{e}");
        let e = parse("[odometry.configurations]\ndesert = [1.0, 1.0]").unwrap_err();
        assert!(
            e.contains("`desert`: not one of the classes industrial, parking_lot, off_road"),
            "{e}"
        );
        let e = parse("[odometry.configurations]\noff_road = [1.5, 1.0]").unwrap_err();
        assert!(e.contains("one α in [0, 1] per sensor (wheel, vo)"), "{e}");
        let imu = "[[odometry.sensors]]\nname = \"imu\"\nrole = \"imu\"\nfields = [false,false,false,false,false,false,false,false,false,false,false,false,true,false,false]";
        let e = parse(&format!("[odometry]\n{imu}")).unwrap_err();
        assert!(
            e.contains("field `ax` is not in the planar filter's state"),
            "{e}"
        );
        let e = parse("[[odometry.sensors]]\nname = \"w\"\nrole = \"wheel_odom\"\nfields = [true]")
            .unwrap_err();
        assert!(e.contains("15 booleans"), "{e}");
        let e = parse("[odometry.filter]\nmode = \"3d\"").unwrap_err();
        assert!(e.contains("filter.mode"), "{e}");
    }
}
