//! Next-best view: obstacle Gaussians, closed-form occlusion integrals, the planner and UR5
//! kinematics (the planner only publishes goals the arm can reach).

pub mod frame;
pub mod gaussian;
pub mod occlusion;
pub mod planner;
pub mod scene_json;
pub mod ur5;
