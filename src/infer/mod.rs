//! Executors of one model file. `cpu` (candle, with autograd for training) is the reference.

pub mod cpu;
pub mod decode;

pub use decode::{decode, Detection, DetectParams};
