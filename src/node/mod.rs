//! The ROS 2 node and its offline twin: `core` (the pipeline stages as plain data), `convert`
//! (outputs to messages), `replay` (bags), `ros` (ros2-client wiring), `parameters` (its parameter services), `play` (bags to DDS).

pub mod convert;
pub mod core;
pub mod obstacle_markers;
pub mod parameters;
pub mod replay;
pub mod ros;
