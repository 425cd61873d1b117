//! The ROS 2 node and its offline twin: `core` (the pipeline stages as plain data), `convert`
//! (outputs to messages), `replay` (bags), `ros` (ros2-client wiring), `play` (bags to DDS).

pub mod convert;
pub mod core;
pub mod replay;
pub mod ros;
