//! The orchard simulator: procedural apple trees, a camera and a Lidar on a UR5, exact
//! ground truth. It makes the training data, the bags in `bags/` and the truth every
//! accuracy figure is measured against.

pub mod board;
pub mod output;
pub mod scenario;
pub mod scene;
pub mod sensors;
pub mod world;
