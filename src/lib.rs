//! ff3d: FF3D fruit detection and next-best-view planning for robotic harvesting.
//!
//! Every stage is a plain function over plain data; ROS messages and bags are converted at
//! the edges ([`msgs`], [`bag`], [`sensor`]).

// `!(x > 0.0)` is how this code rejects NaN along with the out-of-range values; the
// `partial_cmp` spelling clippy suggests hides that.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod bag;
pub mod eval;
pub mod geometry;
pub mod infer;
pub mod mapping;
pub mod model;
pub mod msgs;
pub mod nbv;
pub mod node;
pub mod params;
pub mod pipeline;
pub mod plot;
pub mod sensor;
pub mod sparse;
pub mod train;
pub mod trial;
pub mod sim;
