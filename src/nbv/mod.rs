//! Next-best view: UR5 kinematics (the planner only publishes goals the arm can reach).

pub mod ur5;
