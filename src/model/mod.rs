//! The FF3D detector as a declarative layer graph with named weights, shared by every
//! executor (`infer::cpu`, and the GPU one), and its safetensors weight files.

pub mod config;
pub mod graph;
pub mod weights;

pub use config::ModelConfig;
pub use graph::{build_graph, Graph, Kernel, Node};
