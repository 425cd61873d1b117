//! Executors of one model file. `cpu` (candle, with autograd for training) is the reference.

pub mod cpu;
pub mod decode;
pub mod gpu;
pub mod refine;

pub use decode::{decode, Detection, DetectParams};

use crate::model::weights::Weights;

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
                    let line = format!("detector executor: gpu on {} (detect.executor auto found a GPU)", ctx.describe());
                    Ok((Detector::Gpu(gpu::GpuModel::from_weights(std::sync::Arc::new(ctx), weights)?), line))
                }
                Ok(ctx) => cpu(format!("auto: the only adapter is the software {}; set detect.executor: gpu to use it", ctx.describe())),
                Err(e) => cpu(format!("auto: {e}")),
            },
            other => anyhow::bail!("detect.executor '{other}': expected auto, gpu or cpu"),
        }
    }

    pub fn detect(&self, xyz: &[[f32; 3]], rgb: &[[f32; 3]], params: &DetectParams) -> anyhow::Result<Vec<Detection>> {
        match self {
            Detector::Cpu(m) => Ok(m.detect(xyz, rgb, params)?),
            Detector::Gpu(m) => m.detect(xyz, rgb, params),
        }
    }

    pub fn executor(&self) -> &'static str {
        match self {
            Detector::Cpu(_) => "cpu",
            Detector::Gpu(_) => "gpu",
        }
    }
}
