//! Sensor models: camera, VLP-16, odometry, IMU.

pub mod camera;
pub mod jpeg;
pub mod odometry;
pub mod vlp16;
