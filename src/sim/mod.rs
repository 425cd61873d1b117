//! Simulated sensor data with exact ground truth.

pub mod board;
