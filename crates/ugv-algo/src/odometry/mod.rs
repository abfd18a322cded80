//! Odometry fusion replayed offline: a planar EKF ([`ekf`]) fed by odometry sources whose
//! use is set per sensor in robot_localization's style, with the sensor configuration
//! λ = [α₁…αₙ] of environment-aware sensor fusion applied at every measurement ([`fusion`]).

pub mod ekf;
pub mod fusion;
