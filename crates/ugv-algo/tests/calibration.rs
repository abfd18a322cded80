//! The built-in tables against the calibration files in the wild.

mod common;

use ugv_algo::lidar::{Calibration, OffsetModel};

fn close(a: &Calibration, b: &Calibration, tol_deg: f64) {
    assert_eq!(a.lasers.len(), b.lasers.len());
    assert!((a.distance_lsb_m - b.distance_lsb_m).abs() < 1e-12);
    for (i, (x, y)) in a.lasers.iter().zip(&b.lasers).enumerate() {
        assert!(
            (x.elevation_deg - y.elevation_deg).abs() < tol_deg,
            "laser {i}: {x:?} {y:?}"
        );
        assert!(
            (x.azimuth_offset_deg - y.azimuth_offset_deg).abs() < tol_deg,
            "laser {i}"
        );
    }
    assert_eq!(a.rings(), b.rings());
}

#[test]
fn nebula_vlp16_yaml_is_the_builtin_table_without_offsets() {
    let Some(p) = common::fixture_or_shared(
        "rosbag2/nebula_velodyne/vlp16/VLP16.yaml",
        "ros2-bag/nebula_velodyne/vlp16/VLP16.yaml",
    ) else {
        return common::skip("VLP16.yaml is absent");
    };
    let c = Calibration::from_ros_yaml(&std::fs::read_to_string(p).unwrap()).unwrap();
    close(&c, &Calibration::vlp16_without_offsets(), 1e-9);
    assert!(c.lasers.iter().all(|l| l.vertical_offset_m == 0.0));
    assert_eq!(c.offset_model, OffsetModel::Full);
}

#[test]
fn nebula_vlp32_yaml_matches_the_builtin_vlp32c() {
    let Some(p) = common::shared("ros2-bag/nebula_velodyne/vlp32/VLP32.yaml") else {
        return common::skip("../shared VLP32.yaml is absent");
    };
    let c = Calibration::from_ros_yaml(&std::fs::read_to_string(p).unwrap()).unwrap();
    assert_eq!(c.distance_lsb_m, 0.004);
    close(&c, &Calibration::vlp32c(), 1e-3);
}

#[test]
fn veloview_xml_is_the_builtin_vlp16_table() {
    let Some(p) = common::shared("velodyne-pcap/veloview/VLP-16.xml") else {
        return common::skip("../shared VLP-16.xml is absent");
    };
    let c = Calibration::from_veloview_xml(&std::fs::read_to_string(p).unwrap()).unwrap();
    close(&c, &Calibration::vlp16_without_offsets(), 1e-12);
    assert_eq!(c.source, "veloview-xml");
}
