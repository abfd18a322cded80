//! Sensor models: camera, VLP-16, odometry, IMU.

pub mod camera;
pub use ugv_jpeg as jpeg;
pub mod odometry;
pub mod vlp16;
