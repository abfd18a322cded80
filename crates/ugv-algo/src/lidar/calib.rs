//! Per-laser calibration: built-in tables and the two file formats in the wild.
//!
//! - [`Calibration::vlp16`]: the VLP-16 manual's table (elevations −15, 1, −13, 3, …, 15°) with
//!   the manual's per-laser vertical beam offsets (41.91 mm · tan(−elevation), +11.2 … −11.2 mm)
//!   added to z only, which is what velodyne_decoder does. [`Calibration::hdl32e`] and
//!   [`Calibration::vlp32c`] likewise carry the published elevations and beam heights.
//! - [`Calibration::from_ros_yaml`]: the ROS `velodyne_pointcloud` / nebula YAML
//!   (`vert_correction`, `rot_correction` in rad; `dist_correction`, `vert_offset_correction`,
//!   `horiz_offset_correction` in m; optional `distance_resolution`). Applied with the ROS
//!   model ([`OffsetModel::Full`]); the VLP-16 YAMLs carry zero offsets, so their points have
//!   no vertical offset — the ±11 mm difference to velodyne_decoder is the peers' known split.
//! - [`Calibration::from_veloview_xml`]: VeloView's boost-serialization XML (`vertCorrection_`,
//!   `rotCorrection_` in degrees; `distCorrection_`, `vertOffsetCorrection_`,
//!   `horizOffsetCorrection_` in cm; `distLSB_` in cm), applied with VeloView's model
//!   ([`OffsetModel::Full`]).
//!
//! Not applied: two-point distance corrections (`dist_correction_x/y`, HDL-64E only), focal
//! intensity corrections and min/max intensity. Rings are ranks by elevation, 0 = lowest.

use crate::lidar::error::{LidarError, Result};
use crate::lidar::packet::Model;

/// Corrections of one laser, in the units the geometry uses.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LaserCalibration {
    /// Elevation of the beam, degrees, positive up.
    pub elevation_deg: f64,
    /// Azimuth correction, degrees, subtracted from the firing azimuth (clockwise positive).
    pub azimuth_offset_deg: f64,
    /// Added to the measured distance, metres.
    pub distance_offset_m: f64,
    /// Vertical offset of the beam origin, metres (positive up).
    pub vertical_offset_m: f64,
    /// Horizontal offset of the beam origin, metres.
    pub horizontal_offset_m: f64,
}

impl LaserCalibration {
    /// A laser with only an elevation.
    pub fn elevation(deg: f64) -> Self {
        LaserCalibration {
            elevation_deg: deg,
            azimuth_offset_deg: 0.0,
            distance_offset_m: 0.0,
            vertical_offset_m: 0.0,
            horizontal_offset_m: 0.0,
        }
    }
}

/// How the vertical and horizontal beam offsets enter the point coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OffsetModel {
    /// `xy = d·cosω − v·sinω`, `z = d·sinω + v·cosω`, horizontal offset across the beam
    /// (VeloView, ROS velodyne_pointcloud).
    Full,
    /// `xy = d·cosω`, `z = d·sinω + v` (VLP-16 manual, velodyne_decoder).
    ZOnly,
}

/// A sensor's calibration: one entry per laser, in the packet's channel order.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Calibration {
    /// Metres per distance count (VLP-16/HDL-32E 0.002, VLP-32C 0.004).
    pub distance_lsb_m: f64,
    /// Per laser, indexed by laser id (channel within a firing).
    pub lasers: Vec<LaserCalibration>,
    /// How offsets are applied.
    pub offset_model: OffsetModel,
    /// Where it came from: `built-in vlp16`, `ros-yaml`, `veloview-xml`, ...
    pub source: String,
}

const VLP16_ELEVATIONS: [f64; 16] = [
    -15.0, 1.0, -13.0, 3.0, -11.0, 5.0, -9.0, 7.0, -7.0, 9.0, -5.0, 11.0, -3.0, 13.0, -1.0, 15.0,
];

/// VLP-16 manual: distance from the beam origins' centre to the optical centre, metres.
const VLP16_BEAM_ORIGIN_M: f64 = 0.04191;

const HDL32E_ELEVATIONS: [f64; 32] = [
    -30.67, -9.33, -29.33, -8.00, -28.00, -6.67, -26.67, -5.33, -25.33, -4.00, -24.00, -2.67,
    -22.67, -1.33, -21.33, 0.00, -20.00, 1.33, -18.67, 2.67, -17.33, 4.00, -16.00, 5.33, -14.67,
    6.67, -13.33, 8.00, -12.00, 9.33, -10.67, 10.67,
];

/// HDL-32E beam-origin heights from Velodyne's envelope drawing (86-0106 rev B), metres.
const HDL32E_VERTICAL_OFFSETS_M: [f64; 32] = [
    17.17e-3, 4.76e-3, 16.27e-3, 4.07e-3, 15.4e-3, 3.38e-3, 14.54e-3, 2.7e-3, 13.71e-3, 2.02e-3,
    12.89e-3, 1.35e-3, 12.09e-3, 0.67e-3, 11.31e-3, 0.0, 10.54e-3, -0.67e-3, 9.78e-3, -1.35e-3,
    9.04e-3, -2.02e-3, 8.3e-3, -2.7e-3, 7.58e-3, -3.38e-3, 6.86e-3, -4.07e-3, 6.15e-3, -4.76e-3,
    5.45e-3, -5.45e-3,
];

/// VLP-32C: distance from the rotation axis to the beams' focal point, metres (the vertical
/// offsets follow as `f·tan(−elevation)`, as for the VLP-16).
const VLP32C_BEAM_ORIGIN_M: f64 = 0.0424;

const VLP32C_ELEVATIONS: [f64; 32] = [
    -25.0, -1.0, -1.667, -15.639, -11.31, 0.0, -0.667, -8.843, -7.254, 0.333, -0.333, -6.148,
    -5.333, 1.333, 0.667, -4.0, -4.667, 1.667, 1.0, -3.667, -3.333, 3.333, 2.333, -2.667, -3.0,
    7.0, 4.667, -2.333, -2.0, 15.0, 10.333, -1.333,
];

const VLP32C_AZIMUTH_OFFSETS: [f64; 32] = [
    -1.4, 4.2, -1.4, 1.4, -1.4, 1.4, -4.2, 1.4, -1.4, 4.2, -1.4, 1.4, -4.2, 1.4, -4.2, 1.4, -1.4,
    4.2, -1.4, 4.2, -4.2, 1.4, -1.4, 1.4, -1.4, 1.4, -1.4, 4.2, -4.2, 1.4, -1.4, 1.4,
];

impl Calibration {
    /// Built-in VLP-16 table with the manual's vertical offsets on z (velodyne_decoder's model).
    pub fn vlp16() -> Self {
        let lasers = VLP16_ELEVATIONS
            .iter()
            .map(|&e| LaserCalibration {
                vertical_offset_m: VLP16_BEAM_ORIGIN_M * (-e).to_radians().tan(),
                ..LaserCalibration::elevation(e)
            })
            .collect();
        Calibration {
            distance_lsb_m: 0.002,
            lasers,
            offset_model: OffsetModel::ZOnly,
            source: "built-in vlp16".into(),
        }
    }

    /// Built-in VLP-16 elevations only (ROS `VLP16db.yaml`, nebula `VLP16.yaml`).
    pub fn vlp16_without_offsets() -> Self {
        Calibration {
            distance_lsb_m: 0.002,
            lasers: VLP16_ELEVATIONS
                .iter()
                .map(|&e| LaserCalibration::elevation(e))
                .collect(),
            offset_model: OffsetModel::Full,
            source: "built-in vlp16 (no offsets)".into(),
        }
    }

    /// Built-in HDL-32E table: manual elevations, envelope-drawing beam heights on z.
    pub fn hdl32e() -> Self {
        Calibration {
            distance_lsb_m: 0.002,
            lasers: HDL32E_ELEVATIONS
                .iter()
                .zip(HDL32E_VERTICAL_OFFSETS_M)
                .map(|(&e, v)| LaserCalibration {
                    vertical_offset_m: v,
                    ..LaserCalibration::elevation(e)
                })
                .collect(),
            offset_model: OffsetModel::ZOnly,
            source: "built-in hdl32e".into(),
        }
    }

    /// Built-in VLP-32C table: manual elevations and azimuth offsets, 4 mm distance LSB,
    /// beam heights `42.4 mm·tan(−elevation)` on z.
    pub fn vlp32c() -> Self {
        Calibration {
            distance_lsb_m: 0.004,
            lasers: VLP32C_ELEVATIONS
                .iter()
                .zip(VLP32C_AZIMUTH_OFFSETS)
                .map(|(&e, a)| LaserCalibration {
                    azimuth_offset_deg: a,
                    vertical_offset_m: VLP32C_BEAM_ORIGIN_M * (-e).to_radians().tan(),
                    ..LaserCalibration::elevation(e)
                })
                .collect(),
            offset_model: OffsetModel::ZOnly,
            source: "built-in vlp32c".into(),
        }
    }

    /// The built-in table of a model.
    pub fn builtin(model: Model) -> Self {
        match model {
            Model::Vlp16 => Self::vlp16(),
            Model::Hdl32e => Self::hdl32e(),
            Model::Vlp32c => Self::vlp32c(),
        }
    }

    /// Ring of each laser: rank by elevation, 0 = lowest; equal elevations by laser id.
    pub fn rings(&self) -> Vec<u16> {
        let mut order: Vec<usize> = (0..self.lasers.len()).collect();
        order.sort_by(|&a, &b| {
            self.lasers[a]
                .elevation_deg
                .total_cmp(&self.lasers[b].elevation_deg)
                .then(a.cmp(&b))
        });
        let mut rings = vec![0u16; self.lasers.len()];
        for (rank, &laser) in order.iter().enumerate() {
            rings[laser] = rank as u16;
        }
        rings
    }

    /// Elevation (degrees) of each ring, lowest first.
    pub fn ring_elevations_deg(&self) -> Vec<f64> {
        let mut e: Vec<f64> = self.lasers.iter().map(|l| l.elevation_deg).collect();
        e.sort_by(f64::total_cmp);
        e
    }

    /// Checks the calibration fits a model.
    pub fn check_model(&self, model: Model) -> Result<()> {
        if self.lasers.len() != model.lasers() {
            return Err(LidarError::CalibrationSize {
                model: model.name(),
                expected: model.lasers(),
                found: self.lasers.len(),
            });
        }
        if !(self.distance_lsb_m > 0.0 && self.distance_lsb_m.is_finite()) {
            return Err(LidarError::Calibration {
                format: "built-in",
                what: format!(
                    "distance LSB {} m, expected a positive number",
                    self.distance_lsb_m
                ),
            });
        }
        Ok(())
    }

    /// Parses the ROS `velodyne_pointcloud` / nebula calibration YAML.
    pub fn from_ros_yaml(text: &str) -> Result<Self> {
        const F: &str = "ros-yaml";
        let err = |what: String| LidarError::Calibration { format: F, what };
        let doc: serde_yaml::Value =
            serde_yaml::from_str(text).map_err(|e| err(format!("not YAML: {e}")))?;
        let lasers = doc
            .get("lasers")
            .and_then(|l| l.as_sequence())
            .ok_or_else(|| err("no `lasers` list at the top level".into()))?;
        let lsb = match doc.get("distance_resolution") {
            None => 0.002,
            Some(v) => v.as_f64().ok_or_else(|| {
                err(format!(
                    "distance_resolution is {v:?}, expected a number (m)"
                ))
            })?,
        };
        let mut out: Vec<Option<LaserCalibration>> = vec![None; lasers.len()];
        for (i, l) in lasers.iter().enumerate() {
            let num = |key: &str, required: bool| -> Result<f64> {
                match l.get(key) {
                    None if required => Err(err(format!("lasers[{i}].{key} is missing"))),
                    None => Ok(0.0),
                    Some(v) => v.as_f64().ok_or_else(|| {
                        err(format!("lasers[{i}].{key} is {v:?}, expected a number"))
                    }),
                }
            };
            let id = match l.get("laser_id") {
                None => i,
                Some(v) => v
                    .as_u64()
                    .map(|v| v as usize)
                    .filter(|&v| v < lasers.len())
                    .ok_or_else(|| {
                        err(format!(
                            "lasers[{i}].laser_id is {v:?}, expected 0..{}",
                            lasers.len()
                        ))
                    })?,
            };
            if out[id].is_some() {
                return Err(err(format!("lasers[{i}].laser_id {id} appears twice")));
            }
            out[id] = Some(LaserCalibration {
                elevation_deg: num("vert_correction", true)?.to_degrees(),
                azimuth_offset_deg: num("rot_correction", false)?.to_degrees(),
                distance_offset_m: num("dist_correction", false)?,
                vertical_offset_m: num("vert_offset_correction", false)?,
                horizontal_offset_m: num("horiz_offset_correction", false)?,
            });
        }
        if let Some(n) = doc.get("num_lasers").and_then(|n| n.as_u64()) {
            if n as usize != lasers.len() {
                return Err(err(format!(
                    "num_lasers is {n} but the lasers list has {} entries",
                    lasers.len()
                )));
            }
        }
        Ok(Calibration {
            distance_lsb_m: lsb,
            lasers: out
                .into_iter()
                .map(|l| l.expect("every id filled"))
                .collect(),
            offset_model: OffsetModel::Full,
            source: F.into(),
        })
    }

    /// Parses VeloView's boost-serialization XML; only the `enabled_` lasers are kept.
    pub fn from_veloview_xml(text: &str) -> Result<Self> {
        const F: &str = "veloview-xml";
        let err = |what: String| LidarError::Calibration { format: F, what };
        // VeloView files start with `<!DOCTYPE boost_serialization>`.
        let opts = roxmltree::ParsingOptions {
            allow_dtd: true,
            ..roxmltree::ParsingOptions::default()
        };
        let doc = roxmltree::Document::parse_with_options(text, opts)
            .map_err(|e| err(format!("not XML: {e}")))?;
        let db = doc
            .descendants()
            .find(|n| n.has_tag_name("DB"))
            .ok_or_else(|| err("no <DB> element under <boost_serialization>".into()))?;
        fn child<'a, 'i>(n: roxmltree::Node<'a, 'i>, tag: &str) -> Option<roxmltree::Node<'a, 'i>> {
            n.children().find(|c| c.has_tag_name(tag))
        }
        let number = |n: roxmltree::Node<'_, '_>, what: &str| -> Result<f64> {
            let t = n.text().unwrap_or("").trim();
            t.parse::<f64>().map_err(|_| {
                err(format!(
                    "{what} is {t:?} (line {}), expected a number",
                    doc.text_pos_at(n.range().start).row
                ))
            })
        };
        let lsb_cm = match child(db, "distLSB_") {
            Some(n) => number(n, "distLSB_")?,
            None => 0.2,
        };
        let enabled: Option<Vec<bool>> = child(db, "enabled_").map(|e| {
            e.children()
                .filter(|c| c.has_tag_name("item"))
                .map(|c| c.text().map(str::trim) == Some("1"))
                .collect()
        });
        let points = child(db, "points_").ok_or_else(|| err("no <points_> list in <DB>".into()))?;
        let mut by_id: Vec<(usize, LaserCalibration)> = Vec::new();
        for px in points.descendants().filter(|n| n.has_tag_name("px")) {
            let get = |tag: &str| -> Result<f64> {
                match child(px, tag) {
                    Some(n) => number(n, tag),
                    None => Ok(0.0),
                }
            };
            let id_node = child(px, "id_").ok_or_else(|| {
                err(format!(
                    "<px> at line {} has no <id_>",
                    doc.text_pos_at(px.range().start).row
                ))
            })?;
            let id = number(id_node, "id_")?;
            if !(id >= 0.0 && id.fract() == 0.0) {
                return Err(err(format!("id_ {id} is not a laser index")));
            }
            by_id.push((
                id as usize,
                LaserCalibration {
                    elevation_deg: get("vertCorrection_")?,
                    azimuth_offset_deg: get("rotCorrection_")?,
                    distance_offset_m: get("distCorrection_")? / 100.0,
                    vertical_offset_m: get("vertOffsetCorrection_")? / 100.0,
                    horizontal_offset_m: get("horizOffsetCorrection_")? / 100.0,
                },
            ));
        }
        let count = match &enabled {
            Some(e) => e.iter().filter(|&&on| on).count(),
            None => by_id.len(),
        };
        if count == 0 {
            return Err(err("no enabled lasers (<enabled_> has no 1 item)".into()));
        }
        let mut lasers: Vec<Option<LaserCalibration>> = vec![None; count];
        for (id, l) in by_id {
            if id < count {
                lasers[id] = Some(l);
            }
        }
        let lasers = lasers
            .into_iter()
            .enumerate()
            .map(|(i, l)| l.ok_or_else(|| err(format!("enabled laser {i} has no <px> entry"))))
            .collect::<Result<Vec<_>>>()?;
        Ok(Calibration {
            distance_lsb_m: lsb_cm / 100.0,
            lasers,
            offset_model: OffsetModel::Full,
            source: F.into(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vlp16_rings_rank_by_elevation() {
        let c = Calibration::vlp16();
        let rings = c.rings();
        assert_eq!(rings[0], 0); // −15°
        assert_eq!(rings[15], 15); // +15°
        assert_eq!(rings[1], 8); // +1°
        assert_eq!(rings[14], 7); // −1°
        let mut sorted = rings.clone();
        sorted.sort();
        assert_eq!(sorted, (0..16).collect::<Vec<u16>>());
    }

    #[test]
    fn vlp16_offsets_follow_the_manual() {
        let c = Calibration::vlp16();
        assert!((c.lasers[0].vertical_offset_m - 0.0112).abs() < 1e-4);
        assert!((c.lasers[15].vertical_offset_m + 0.0112).abs() < 1e-4);
        assert!((c.lasers[1].vertical_offset_m + 0.0007).abs() < 1e-4);
    }

    #[test]
    fn ros_yaml_minimal() {
        let y = "lasers:\n  - {laser_id: 1, vert_correction: 0.1}\n  - {laser_id: 0, vert_correction: -0.2, rot_correction: 0.01, vert_offset_correction: 0.02}\nnum_lasers: 2\ndistance_resolution: 0.004\n";
        let c = Calibration::from_ros_yaml(y).unwrap();
        assert_eq!(c.distance_lsb_m, 0.004);
        assert!((c.lasers[0].elevation_deg - (-0.2f64).to_degrees()).abs() < 1e-12);
        assert!((c.lasers[1].elevation_deg - 0.1f64.to_degrees()).abs() < 1e-12);
        assert_eq!(c.lasers[0].vertical_offset_m, 0.02);
    }

    #[test]
    fn ros_yaml_errors_name_the_field() {
        let e = Calibration::from_ros_yaml("lasers:\n  - {laser_id: 0}\n").unwrap_err();
        assert!(
            e.to_string()
                .contains("lasers[0].vert_correction is missing"),
            "{e}"
        );
        let e = Calibration::from_ros_yaml("foo: 1").unwrap_err();
        assert!(e.to_string().contains("lasers"), "{e}");
        let e = Calibration::from_ros_yaml("lasers:\n  - {laser_id: 0, vert_correction: 0}\n  - {laser_id: 0, vert_correction: 0}\n").unwrap_err();
        assert!(e.to_string().contains("twice"), "{e}");
    }

    #[test]
    fn veloview_xml_minimal() {
        let x = r#"<?xml version="1.0"?><boost_serialization><DB><distLSB_>0.2</distLSB_>
            <enabled_><count>3</count><item>1</item><item>1</item><item>0</item></enabled_>
            <points_><count>3</count>
            <item><px><id_>0</id_><vertCorrection_>-15</vertCorrection_><vertOffsetCorrection_>1.5</vertOffsetCorrection_></px></item>
            <item><px><id_>1</id_><vertCorrection_>1</vertCorrection_><rotCorrection_>-0.5</rotCorrection_></px></item>
            <item><px><id_>2</id_><vertCorrection_>3</vertCorrection_></px></item>
            </points_></DB></boost_serialization>"#;
        let c = Calibration::from_veloview_xml(x).unwrap();
        assert_eq!(c.lasers.len(), 2);
        assert!((c.distance_lsb_m - 0.002).abs() < 1e-15);
        assert!((c.lasers[0].vertical_offset_m - 0.015).abs() < 1e-15);
        assert_eq!(c.lasers[1].azimuth_offset_deg, -0.5);
        let e = Calibration::from_veloview_xml("<a>").unwrap_err();
        assert!(e.to_string().contains("not XML"), "{e}");
    }
}
