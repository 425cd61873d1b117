//! Sensor data at the edges: PointCloud2 and Image conversion, the camera model,
//! colorization and message synchronization.

pub mod camera;
pub mod colorize;
pub mod image;
pub mod pointcloud;
pub mod sync;
