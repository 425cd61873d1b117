//! Executors of one model file. `cpu` (candle, with autograd for training) is the reference.

pub mod cpu;
pub mod decode;
pub mod gpu;
pub mod refine;

pub use decode::{decode, Detection, DetectParams};

use crate::model::weights::Weights;
use crate::sensor::colorize::ColoredPoints;

/// The detector's input from one colourised scan.
pub struct DetectorInput {
    pub xyz: Vec<[f32; 3]>,
    /// 0..1.
    pub rgb: Vec<[f32; 3]>,
    /// Points before thinning (more than `xyz.len()` when the scan was thinned).
    pub before_thinning: usize,
    /// Points left out for lying beyond the detector grid's reach
    /// ([`crate::model::config::ModelConfig::grid_reach_m`]): a Lidar returns no such point, a
    /// corrupt cloud may.
    pub outside_grid: usize,
    /// Points left out for lying farther than `detect.max_range_m` from the camera (inside
    /// the grid's reach).
    pub beyond_range: usize,
}

/// The coloured points (camera frame) and, for a model trained with them
/// (`hidden_points_rgb`), the hidden ones in that colour, less those beyond the grid's reach at
/// the model's voxel size and those farther than `max_range_m` from the camera (0: no limit;
/// both counted); thinned evenly (every k-th point) to at most `max_points`.
pub fn detector_input(colored: &ColoredPoints, config: &crate::model::config::ModelConfig, max_points: usize, max_range_m: f64) -> DetectorInput {
    let hidden: &[[f32; 3]] = if config.hidden_points_rgb.is_some() { &colored.hidden_xyz } else { &[] };
    let hidden_rgb = config.hidden_points_rgb.unwrap_or_default();
    let reach = config.grid_reach_m();
    let inside = |p: &[f32; 3]| p.iter().all(|x| x.abs() < reach);
    let range2 = if max_range_m > 0.0 { max_range_m * max_range_m } else { f64::INFINITY };
    let near = |p: &[f32; 3]| p.iter().map(|x| (*x as f64) * (*x as f64)).sum::<f64>() <= range2;
    let points = || colored.xyz.iter().zip(colored.rgb.iter().map(|c| c.map(|x| x as f32 / 255.0))).chain(hidden.iter().map(|p| (p, hidden_rgb))).filter(|(p, _)| inside(p) && near(p));
    let outside_grid = colored.xyz.iter().chain(hidden).filter(|p| !inside(p)).count();
    let beyond_range = colored.xyz.iter().chain(hidden).filter(|p| inside(p) && !near(p)).count();
    let before_thinning = colored.xyz.len() + hidden.len() - outside_grid - beyond_range;
    let step = before_thinning.div_ceil(max_points.max(1)).max(1);
    let (xyz, rgb) = points().step_by(step).map(|(p, c)| (*p, c)).unzip();
    DetectorInput { xyz, rgb, before_thinning, outside_grid, beyond_range }
}

/// The detector behind one call site: the CPU (candle) or the GPU (wgpu) executor of the
/// same weight file.
pub enum Detector {
    Cpu(cpu::CpuModel),
    Gpu(gpu::GpuModel),
}

impl Detector {
    /// `executor`: `cpu`, `gpu` (an error when there is no adapter) or `auto` (a hardware
    /// adapter when there is one, else the CPU executor; a software adapter such as Mesa's
    /// llvmpipe is slower than the CPU executor, so `auto` takes it only when asked with
    /// `gpu`). Returns the detector and one line saying which executor runs and why.
    pub fn load(weights: &Weights, executor: &str) -> anyhow::Result<(Detector, String)> {
        let cpu = |why: String| -> anyhow::Result<(Detector, String)> { Ok((Detector::Cpu(cpu::CpuModel::from_weights(weights)?), format!("detector executor: cpu ({why})"))) };
        match executor {
            "cpu" => cpu("detect.executor is cpu".into()),
            "gpu" => {
                let ctx = std::sync::Arc::new(gpu::GpuContext::new()?);
                let line = format!("detector executor: gpu on {} (detect.executor is gpu)", ctx.describe());
                Ok((Detector::Gpu(gpu::GpuModel::from_weights(ctx, weights)?), line))
            }
            "auto" => match gpu::GpuContext::new() {
                Ok(ctx) if ctx.adapter_info.device_type != wgpu::DeviceType::Cpu => {
                    let described = ctx.describe();
                    // A GPU that opens but cannot hold the model (its limits, a driver fault)
                    // leaves `auto` on the CPU executor, saying why, rather than no detector.
                    match gpu::GpuModel::from_weights(std::sync::Arc::new(ctx), weights) {
                        Ok(m) => Ok((Detector::Gpu(m), format!("detector executor: gpu on {described} (detect.executor auto found a GPU)"))),
                        Err(e) => cpu(format!("auto: the GPU {described} could not build the model: {e:#}")),
                    }
                }
                Ok(ctx) => cpu(format!("auto: the only adapter is the software {}; set detect.executor: gpu to use it", ctx.describe())),
                Err(e) => cpu(format!("auto: {e}")),
            },
            other => anyhow::bail!("detect.executor '{other}': expected auto, gpu or cpu"),
        }
    }

    /// Why the GPU device was lost, once it is (every later detection fails: the caller should
    /// restart); None for the CPU executor.
    pub fn device_lost(&self) -> Option<String> {
        match self {
            Detector::Cpu(_) => None,
            Detector::Gpu(m) => m.ctx.lost(),
        }
    }

    pub fn detect(&self, xyz: &[[f32; 3]], rgb: &[[f32; 3]], params: &DetectParams) -> anyhow::Result<Vec<Detection>> {
        match self {
            Detector::Cpu(m) => Ok(m.detect(xyz, rgb, params)?),
            Detector::Gpu(m) => m.detect(xyz, rgb, params),
        }
    }

    pub fn config(&self) -> &crate::model::config::ModelConfig {
        match self {
            Detector::Cpu(m) => &m.graph.config,
            Detector::Gpu(m) => &m.graph.config,
        }
    }

    pub fn executor(&self) -> &'static str {
        match self {
            Detector::Cpu(_) => "cpu",
            Detector::Gpu(_) => "gpu",
        }
    }
}
