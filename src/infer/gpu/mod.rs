//! The GPU executor: the same layer graph and weight file as `cpu`, run as WGSL compute
//! shaders through wgpu. Coordinates and kernel maps (neighbour tables) are built on the CPU
//! with the same `sparse::kmap` code the CPU executor uses, so both executors see identical
//! coordinate sets; all feature arithmetic runs on the GPU:
//! - `conv.wgsl` / `conv_tiled.wgsl`: every convolution kind (submanifold k3, strided k3/k1,
//!   generative transposed k2 as an 8-offset table with one live entry per output, 1×1
//!   heads), output-stationary over a neighbour table, batch norm folded into weights and
//!   bias at load, the residual block's add and ReLU/ELU fused;
//! - `gather_add.wgsl`: union add, the row gather of pruning, and a residual add the conv
//!   could not take;
//! - `select.wgsl`: the heads' candidate selection (scores over the threshold, compacted);
//! - `max_pool.wgsl`: k2 s2 max pool.
//! Pruning's top-k selection reads the coarser head's class logits back and selects on the
//! CPU; of the heads, only the surviving candidates are read back, and the boxes (exp of the
//! distances), per-level top-k and 3D NMS are finished on the CPU.

use std::collections::HashMap;
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use wgpu::util::DeviceExt;

use crate::infer::decode::{decode, Detection, DetectParams, LevelOutput};
use crate::model::{build_graph, Graph, Kernel, Node};
use crate::model::weights::Weights;
use crate::sparse::hash::CoordHash;
use crate::sparse::{kmap, voxelize, Coord};

const BN_EPS: f32 = 1e-5;
const WORKGROUP: u32 = 64;

/// A wgpu device with the compute pipelines, created once.
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub adapter_info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
    conv: wgpu::ComputePipeline,
    conv_tiled: wgpu::ComputePipeline,
    /// Which conv kernel runs: the workgroup-tiled one on hardware GPUs, the plain one per
    /// output on software adapters (llvmpipe pays more for barriers than it saves in loads:
    /// 20.7 s vs 6.8 s per 100 000-point scan). `FF3D_GPU_CONV=tiled|plain` overrides.
    pub tiled: bool,
    gather_add: wgpu::ComputePipeline,
    max_pool: wgpu::ComputePipeline,
    select: wgpu::ComputePipeline,
    /// Feature, table and index buffers by size class (power of two bytes), returned after
    /// each scan and reused by the next one of similar size instead of reallocated.
    pool: std::sync::Mutex<HashMap<u64, Vec<wgpu::Buffer>>>,
    pub allocations: std::sync::atomic::AtomicU64,
}

/// Buffers kept per size class at most.
const POOL_PER_CLASS: usize = 64;

/// Picks an adapter honouring `WGPU_BACKEND`, `WGPU_ADAPTER_NAME` and `WGPU_POWER_PREF`.
/// `Err` says why there is none.
pub fn select_adapter() -> Result<wgpu::Adapter> {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let backends = wgpu::Backends::from_env().unwrap_or(wgpu::Backends::all());
    if let Ok(name) = std::env::var("WGPU_ADAPTER_NAME") {
        let want = name.to_lowercase();
        let adapters = pollster::block_on(instance.enumerate_adapters(backends));
        let names: Vec<String> = adapters.iter().map(|a| a.get_info().name).collect();
        return adapters
            .into_iter()
            .find(|a| a.get_info().name.to_lowercase().contains(&want))
            .with_context(|| format!("WGPU_ADAPTER_NAME='{name}' matches none of the adapters {names:?}"));
    }
    let options = wgpu::RequestAdapterOptions { power_preference: wgpu::PowerPreference::from_env().unwrap_or(wgpu::PowerPreference::HighPerformance), ..Default::default() };
    pollster::block_on(instance.request_adapter(&options)).map_err(|e| anyhow::anyhow!("no wgpu adapter ({e}); on a machine without a GPU install Mesa's software Vulkan: apt-get install mesa-vulkan-drivers"))
}

impl GpuContext {
    pub fn new() -> Result<Self> {
        let adapter = select_adapter()?;
        let info = adapter.get_info();
        if !adapter.get_downlevel_capabilities().flags.contains(wgpu::DownlevelFlags::COMPUTE_SHADERS) {
            bail!("adapter {} ({:?}) has no compute shaders", info.name, info.backend);
        }
        // The adapter's own limits, not the defaults: big scans need big storage buffers.
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("ff3d"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .with_context(|| format!("opening adapter {}", info.name))?;
        let pipeline = |name: &str, src: &str| {
            let module = device.create_shader_module(wgpu::ShaderModuleDescriptor { label: Some(name), source: wgpu::ShaderSource::Wgsl(src.into()) });
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(name),
                layout: None,
                module: &module,
                entry_point: Some("main"),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        let conv = pipeline("conv", include_str!("shaders/conv.wgsl"));
        let conv_tiled = pipeline("conv_tiled", include_str!("shaders/conv_tiled.wgsl"));
        let tiled = match std::env::var("FF3D_GPU_CONV").as_deref() {
            Ok("tiled") => true,
            Ok("plain") => false,
            _ => info.device_type != wgpu::DeviceType::Cpu,
        };
        let gather_add = pipeline("gather_add", include_str!("shaders/gather_add.wgsl"));
        let max_pool = pipeline("max_pool", include_str!("shaders/max_pool.wgsl"));
        let select = pipeline("select", include_str!("shaders/select.wgsl"));
        Ok(GpuContext { device, queue, adapter_info: info, limits, conv, conv_tiled, tiled, gather_add, max_pool, select, pool: Default::default(), allocations: Default::default() })
    }

    /// "name (backend, device type)".
    pub fn describe(&self) -> String {
        format!("{} ({:?}, {:?})", self.adapter_info.name, self.adapter_info.backend, self.adapter_info.device_type)
    }

    /// A buffer of at least `bytes` from the pool (or a new one of the size class).
    fn take(&self, label: &str, bytes: u64) -> Result<wgpu::Buffer> {
        self.check_size(label, bytes)?;
        let class = bytes.max(256).next_power_of_two().min(self.limits.max_storage_buffer_binding_size as u64).max(bytes);
        if let Some(b) = self.pool.lock().expect("pool lock").get_mut(&class).and_then(Vec::pop) {
            return Ok(b);
        }
        self.allocations.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        Ok(self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: class,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        }))
    }

    /// Returns a buffer for the next scan.
    fn give(&self, b: wgpu::Buffer) {
        let mut pool = self.pool.lock().expect("pool lock");
        let v = pool.entry(b.size()).or_default();
        if v.len() < POOL_PER_CLASS {
            v.push(b);
        }
    }

    /// A pooled buffer holding `data` (written before the next submission).
    fn upload(&self, label: &str, data: &[u8]) -> Result<wgpu::Buffer> {
        let b = self.take(label, data.len().max(4) as u64)?;
        if !data.is_empty() {
            self.queue.write_buffer(&b, 0, data);
        }
        Ok(b)
    }

    /// A buffer holding `data` for the model's lifetime (weights), not pooled.
    fn storage(&self, label: &str, data: &[u8]) -> Result<wgpu::Buffer> {
        self.check_size(label, data.len() as u64)?;
        // A zero-size binding is invalid: pad empty data to one word.
        let data = if data.is_empty() { &[0u8; 4][..] } else { data };
        Ok(self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents: data, usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC }))
    }

    fn output(&self, label: &str, floats: usize) -> Result<wgpu::Buffer> {
        self.take(label, (floats.max(1) * 4) as u64)
    }

    fn uniform(&self, words: &[u32]) -> wgpu::Buffer {
        self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some("params"), contents: bytemuck::cast_slice(words), usage: wgpu::BufferUsages::UNIFORM })
    }

    fn check_size(&self, label: &str, bytes: u64) -> Result<()> {
        let max = self.limits.max_storage_buffer_binding_size as u64;
        if bytes > max {
            bail!("{label}: {bytes} bytes exceed the adapter's max_storage_buffer_binding_size {max}; thin the cloud (detect.max_points)");
        }
        Ok(())
    }

    /// Workgroups for `threads` invocations, folded into two dimensions under the
    /// per-dimension limit.
    fn groups(&self, threads: usize) -> Result<(u32, u32)> {
        let wg = (threads as u64).div_ceil(WORKGROUP as u64).max(1);
        let max = self.limits.max_compute_workgroups_per_dimension as u64;
        let x = wg.min(max);
        let y = wg.div_ceil(x);
        if y > max {
            bail!("{threads} invocations exceed {max}x{max} workgroups");
        }
        Ok((x as u32, y as u32))
    }

    fn dispatch(&self, enc: &mut wgpu::CommandEncoder, pipeline: &wgpu::ComputePipeline, buffers: &[&wgpu::Buffer], threads: usize) -> Result<()> {
        let (x, y) = self.groups(threads)?;
        self.dispatch_groups(enc, pipeline, buffers, (x, y, 1));
        Ok(())
    }

    fn dispatch_groups(&self, enc: &mut wgpu::CommandEncoder, pipeline: &wgpu::ComputePipeline, buffers: &[&wgpu::Buffer], groups: (u32, u32, u32)) {
        let layout = pipeline.get_bind_group_layout(0);
        let entries: Vec<wgpu::BindGroupEntry> = buffers.iter().enumerate().map(|(i, b)| wgpu::BindGroupEntry { binding: i as u32, resource: b.as_entire_binding() }).collect();
        let bind = self.device.create_bind_group(&wgpu::BindGroupDescriptor { label: None, layout: &layout, entries: &entries });
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: None, timestamp_writes: None });
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, &bind, &[]);
        pass.dispatch_workgroups(groups.0, groups.1, groups.2);
    }

    /// Copies `floats` values of `buffer` back to the host (submits `enc` first).
    fn read(&self, enc: wgpu::CommandEncoder, buffer: &wgpu::Buffer, floats: usize) -> Result<Vec<f32>> {
        let mut enc = enc;
        let size = (floats * 4) as u64;
        if size == 0 {
            self.queue.submit([enc.finish()]);
            return Ok(Vec::new());
        }
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor { label: Some("readback"), size, usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ, mapped_at_creation: false });
        enc.copy_buffer_to_buffer(buffer, 0, &staging, 0, size);
        self.queue.submit([enc.finish()]);
        let slice = staging.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| anyhow::anyhow!("waiting for the GPU: {e:?}"))?;
        rx.recv().context("readback callback")?.map_err(|e| anyhow::anyhow!("mapping the readback buffer: {e:?}"))?;
        let data = slice.get_mapped_range().map_err(|e| anyhow::anyhow!("reading the mapped buffer: {e:?}"))?;
        let out = bytemuck::cast_slice::<u8, f32>(&data).to_vec();
        drop(data);
        staging.unmap();
        Ok(out)
    }
}

/// A sparse tensor with its features on the GPU.
#[derive(Clone)]
struct GpuSparse {
    coords: Arc<Vec<Coord>>,
    hash: Arc<CoordHash>,
    stride: i32,
    feats: Arc<wgpu::Buffer>,
    channels: usize,
}

/// One conv's folded weights, uploaded at load.
struct ConvWeights {
    w: wgpu::Buffer,
    bias: Option<wgpu::Buffer>,
}

/// What the executor does at each graph node.
#[derive(Clone, Copy, PartialEq)]
enum Plan {
    /// A conv with the batch norm and activation that follow it fused in: the result is
    /// stored at `store` (the last fused node) as well.
    Conv { store: usize, act: u32, residual: Option<usize> },
    /// Already computed by the conv it was fused into.
    Fused,
    /// A residual add with the ReLU that follows it fused in.
    Add { store: usize, relu: bool },
    Other,
}

/// Host-side head outputs of one level.
pub struct GpuHead {
    pub coords: Vec<Coord>,
    pub stride: i32,
    pub cls: Vec<f32>,
    pub ctr: Vec<f32>,
    pub reg: Vec<f32>,
    pub occ: Vec<f32>,
    /// All sites' class logits when only survivors were read back and a pruning needs them.
    pub pruning_cls: Option<(Vec<Coord>, Vec<f32>)>,
}

pub struct GpuModel {
    pub ctx: Arc<GpuContext>,
    pub graph: Graph,
    plan: Vec<Plan>,
    convs: HashMap<usize, ConvWeights>,
    /// Per level: cls (weight, bias), ctr, reg (scaled), occ (weight, bias).
    heads: Vec<[ConvWeights; 4]>,
    dummy: wgpu::Buffer,
}

fn tensor<'a>(w: &'a Weights, name: &str) -> Result<&'a crate::model::weights::WeightTensor> {
    w.tensors.get(name).with_context(|| format!("weight tensor '{name}' missing"))
}

impl GpuModel {
    /// Uploads a weight file's tensors with every batch norm folded into its conv.
    pub fn from_weights(ctx: Arc<GpuContext>, weights: &Weights) -> Result<Self> {
        let graph = build_graph(&weights.config).map_err(anyhow::Error::msg)?;
        let n = graph.nodes.len();
        let mut uses = vec![0usize; n];
        for node in &graph.nodes {
            for i in inputs(node) {
                uses[i] += 1;
            }
        }
        let mut plan = vec![Plan::Other; n];
        let mut convs = HashMap::new();
        for (id, node) in graph.nodes.iter().enumerate() {
            if plan[id] == Plan::Fused {
                continue;
            }
            match node {
                Node::Conv { name, kernel, c_in, c_out, .. } => {
                    let wt = tensor(weights, &format!("{name}.weight"))?;
                    let k = kernel.volume();
                    if wt.data.len() != k * c_in * c_out {
                        bail!("weight tensor '{name}.weight' has {} values, the graph needs {k}x{c_in}x{c_out}", wt.data.len());
                    }
                    let mut w = wt.data.clone();
                    let mut bias = None;
                    let mut store = id;
                    // Fold a batch norm that alone consumes this conv.
                    if let Some((bn_id, Node::BatchNorm { name: bn, .. })) = graph.nodes.iter().enumerate().skip(id + 1).find(|(_, m)| inputs(m).contains(&id)) {
                        if uses[id] == 1 {
                            let (g, b, mu, var) = (tensor(weights, &format!("{bn}.weight"))?, tensor(weights, &format!("{bn}.bias"))?, tensor(weights, &format!("{bn}.running_mean"))?, tensor(weights, &format!("{bn}.running_var"))?);
                            let mut bb = vec![0f32; *c_out];
                            for co in 0..*c_out {
                                let s = g.data[co] / (var.data[co] + BN_EPS).sqrt();
                                for r in 0..k * c_in {
                                    w[r * c_out + co] *= s;
                                }
                                bb[co] = b.data[co] - mu.data[co] * s;
                            }
                            bias = Some(bb);
                            plan[bn_id] = Plan::Fused;
                            store = bn_id;
                        }
                    }
                    // A residual add that alone consumes it, when the other operand is ready
                    // before this conv runs.
                    let mut residual = None;
                    if uses[store] == 1 {
                        if let Some((a_id, Node::Add { a, b })) = graph.nodes.iter().enumerate().skip(store + 1).find(|(_, m)| inputs(m).contains(&store)) {
                            let other = if *a == store { *b } else { *a };
                            if other < id {
                                residual = Some(other);
                                plan[a_id] = Plan::Fused;
                                store = a_id;
                            }
                        }
                    }
                    // And an activation that alone consumes the result.
                    let mut act = 0;
                    if uses[store] == 1 {
                        if let Some((a_id, m)) = graph.nodes.iter().enumerate().skip(store + 1).find(|(_, m)| inputs(m).contains(&store)) {
                            let code = match m {
                                Node::Relu { .. } => 1,
                                Node::Elu { .. } => 2,
                                _ => 0,
                            };
                            if code != 0 {
                                act = code;
                                plan[a_id] = Plan::Fused;
                                store = a_id;
                            }
                        }
                    }
                    plan[id] = Plan::Conv { store, act, residual };
                    convs.insert(id, ConvWeights { w: ctx.storage(name, bytemuck::cast_slice(&w))?, bias: bias.map(|b| ctx.storage(name, bytemuck::cast_slice(&b))).transpose()? });
                }
                Node::Add { .. } => {
                    let mut store = id;
                    let mut relu = false;
                    if uses[id] == 1 {
                        if let Some((r_id, Node::Relu { .. })) = graph.nodes.iter().enumerate().skip(id + 1).find(|(_, m)| inputs(m).contains(&id)) {
                            relu = true;
                            plan[r_id] = Plan::Fused;
                            store = r_id;
                        }
                    }
                    plan[id] = Plan::Add { store, relu };
                }
                _ => {}
            }
        }
        let classes = weights.config.classes.len();
        let scale = tensor(weights, "head.scale")?;
        let c = weights.config.head_channels;
        let mut heads = Vec::new();
        for level in 0..weights.config.head_levels {
            let mut reg = tensor(weights, "head.reg.weight")?.data.clone();
            for v in reg.iter_mut() {
                *v *= scale.data[level];
            }
            let up = |name: &str, data: &[f32], want: usize| -> Result<wgpu::Buffer> {
                if data.len() != want {
                    bail!("weight tensor '{name}' has {} values, expected {want}", data.len());
                }
                ctx.storage(name, bytemuck::cast_slice(data))
            };
            heads.push([
                ConvWeights { w: up("head.cls.weight", &tensor(weights, "head.cls.weight")?.data, c * classes)?, bias: Some(up("head.cls.bias", &tensor(weights, "head.cls.bias")?.data, classes)?) },
                ConvWeights { w: up("head.ctr.weight", &tensor(weights, "head.ctr.weight")?.data, c)?, bias: None },
                ConvWeights { w: up("head.reg.weight", &reg, c * 6)?, bias: None },
                ConvWeights { w: up("head.occ.weight", &tensor(weights, "head.occ.weight")?.data, c)?, bias: Some(up("head.occ.bias", &tensor(weights, "head.occ.bias")?.data, 1)?) },
            ]);
        }
        let dummy = ctx.storage("dummy", &[0u8; 16])?;
        Ok(GpuModel { ctx, graph, plan, convs, heads, dummy })
    }

    #[allow(clippy::too_many_arguments)]
    fn conv(&self, enc: &mut wgpu::CommandEncoder, keep: &mut Vec<wgpu::Buffer>, x: &GpuSparse, kernel: Kernel, c_in: usize, c_out: usize, wts: &ConvWeights, act: u32, residual: Option<&GpuSparse>) -> Result<GpuSparse> {
        let (coords, hash, stride, table, k): (Arc<Vec<Coord>>, Arc<CoordHash>, i32, Vec<i32>, usize) = match kernel {
            Kernel::One => (x.coords.clone(), x.hash.clone(), x.stride, (0..x.coords.len() as i32).collect(), 1),
            Kernel::Sub3 => (x.coords.clone(), x.hash.clone(), x.stride, kmap::submanifold(&x.coords, &x.hash, x.stride, 3).neighbour_table(), 27),
            Kernel::Down3 | Kernel::Down1 => {
                let kk = if kernel == Kernel::Down3 { 3 } else { 1 };
                let (c, h, map) = kmap::strided(&x.coords, &x.hash, x.stride, kk);
                (Arc::new(c), Arc::new(h), x.stride * 2, map.neighbour_table(), map.volume())
            }
            Kernel::Up2 => {
                let (c, h, map) = kmap::generative_transpose(&x.coords, x.stride);
                // Children are parent-major (row = parent·8 + offset): one live entry each.
                let mut t = vec![-1i32; map.n_out * 8];
                for o in 0..map.n_out {
                    t[o * 8 + o % 8] = (o / 8) as i32;
                }
                (Arc::new(c), Arc::new(h), x.stride / 2, t, 8)
            }
        };
        let n_out = coords.len();
        let table_buf = self.ctx.upload("table", bytemuck::cast_slice(&table))?;
        let y = self.ctx.output("conv out", n_out * c_out)?;
        let bias = wts.bias.as_ref().unwrap_or(&self.dummy);
        if let Some(r) = residual {
            if r.coords.len() != n_out || r.channels != c_out {
                bail!("a fused residual add of {}x{} onto {n_out}x{c_out}", r.coords.len(), r.channels);
            }
        }
        let (has_res, res) = match residual {
            Some(r) => (1u32, &*r.feats),
            None => (0u32, &self.dummy),
        };
        if self.ctx.tiled {
            // 16×16 tiles: channel tiles along x, site tiles along y, folded into z past the limit.
            let max = self.ctx.limits.max_compute_workgroups_per_dimension;
            let (cx, rows) = (c_out.div_ceil(16) as u32, n_out.div_ceil(16).max(1) as u32);
            let (ry, rz) = (rows.min(max), rows.div_ceil(max));
            if rz > max || cx > max {
                bail!("a {n_out}-site conv needs more workgroups than the adapter allows");
            }
            let params = self.ctx.uniform(&[n_out as u32, k as u32, c_in as u32, c_out as u32, act, u32::from(wts.bias.is_some()), ry, has_res]);
            self.ctx.dispatch_groups(enc, &self.ctx.conv_tiled, &[&x.feats, &table_buf, &wts.w, bias, &y, &params, res], (cx, ry, rz));
            keep.push(params);
        } else {
            let params = self.ctx.uniform(&[n_out as u32, k as u32, c_in as u32, c_out as u32, act, u32::from(wts.bias.is_some()), has_res, 0]);
            self.ctx.dispatch(enc, &self.ctx.conv, &[&x.feats, &table_buf, &wts.w, bias, &y, &params, res], n_out * c_out)?;
            keep.push(params);
        }
        keep.push(table_buf);
        Ok(GpuSparse { coords, hash, stride, feats: Arc::new(y), channels: c_out })
    }

    fn gather_add(&self, enc: &mut wgpu::CommandEncoder, keep: &mut Vec<wgpu::Buffer>, a: &wgpu::Buffer, ia: &[i32], b: Option<(&wgpu::Buffer, &[i32])>, c: usize, relu: bool) -> Result<wgpu::Buffer> {
        let n = ia.len();
        let ia_buf = self.ctx.upload("rows a", bytemuck::cast_slice(ia))?;
        let none = vec![-1i32; n];
        let (b_buf, ib) = match b {
            Some((buf, ib)) => (buf, ib),
            None => (&self.dummy, none.as_slice()),
        };
        let ib_buf = self.ctx.upload("rows b", bytemuck::cast_slice(ib))?;
        let y = self.ctx.output("gather out", n * c)?;
        let params = self.ctx.uniform(&[n as u32, c as u32, u32::from(relu), 0]);
        self.ctx.dispatch(enc, &self.ctx.gather_add, &[a, &ia_buf, b_buf, &ib_buf, &y, &params], n * c)?;
        keep.extend([ia_buf, ib_buf, params]);
        Ok(y)
    }

    /// The heads' outputs for coloured points (m) as the CPU executor's `forward` gives them.
    pub fn forward(&self, voxels: &crate::sparse::Voxels) -> Result<Vec<GpuHead>> {
        self.run(voxels, None)
    }

    /// With `survivors: Some(threshold)`, each head returns only the sites some class scores
    /// above `threshold` at (selected on the GPU; only those are read back), in site order.
    fn run(&self, voxels: &crate::sparse::Voxels, survivors: Option<f64>) -> Result<Vec<GpuHead>> {
        let prune_sources: std::collections::HashSet<usize> = self.graph.nodes.iter().filter_map(|n| if let Node::Prune { by, .. } = n { Some(*by) } else { None }).collect();
        let ctx = &self.ctx;
        let flat: Vec<f32> = voxels.features.iter().flatten().copied().collect();
        let input = GpuSparse {
            coords: Arc::new(voxels.coords.clone()),
            hash: Arc::new(CoordHash::from_coords(&voxels.coords)),
            stride: 1,
            feats: Arc::new(ctx.upload("input", bytemuck::cast_slice(&flat))?),
            channels: 3,
        };
        let mut input = Some(input);
        let mut values: Vec<Option<GpuSparse>> = vec![None; self.graph.nodes.len()];
        let mut heads: HashMap<usize, GpuHead> = HashMap::new();
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        let mut keep: Vec<wgpu::Buffer> = Vec::new();
        let get = |values: &Vec<Option<GpuSparse>>, i: usize| -> Result<GpuSparse> { values[i].clone().with_context(|| format!("graph node {i} has no value yet")) };
        for (id, node) in self.graph.nodes.iter().enumerate() {
            match (node, self.plan[id]) {
                (_, Plan::Fused) => {}
                (Node::Input, _) => values[id] = Some(input.take().context("the graph has one input")?),
                (Node::Conv { x, kernel, c_in, c_out, .. }, Plan::Conv { store, act, residual }) => {
                    let res = residual.map(|r| get(&values, r)).transpose()?;
                    let y = self.conv(&mut enc, &mut keep, &get(&values, *x)?, *kernel, *c_in, *c_out, &self.convs[&id], act, res.as_ref())?;
                    values[id] = Some(y.clone());
                    values[store] = Some(y);
                }
                (Node::Add { a, b }, Plan::Add { store, relu }) => {
                    let (a, b) = (get(&values, *a)?, get(&values, *b)?);
                    let idx: Vec<i32> = (0..a.coords.len() as i32).collect();
                    let y = self.gather_add(&mut enc, &mut keep, &a.feats, &idx, Some((&b.feats, &idx)), a.channels, relu)?;
                    let v = GpuSparse { feats: Arc::new(y), ..a };
                    values[id] = Some(v.clone());
                    values[store] = Some(v);
                }
                (Node::BatchNorm { .. } | Node::Relu { .. } | Node::Elu { .. }, _) => bail!("graph node {id}: a batch norm or activation that does not follow a conv alone is not supported by the GPU executor"),
                (Node::MaxPool { x }, _) => {
                    let x = get(&values, *x)?;
                    let (coords, hash, map) = kmap::strided(&x.coords, &x.hash, x.stride, 2);
                    let table = map.neighbour_table();
                    let t = ctx.upload("pool table", bytemuck::cast_slice(&table))?;
                    let y = ctx.output("pool out", map.n_out * x.channels)?;
                    let params = ctx.uniform(&[map.n_out as u32, x.channels as u32, 0, 0]);
                    ctx.dispatch(&mut enc, &ctx.max_pool, &[&x.feats, &t, &y, &params], map.n_out * x.channels)?;
                    keep.extend([t, params]);
                    values[id] = Some(GpuSparse { coords: Arc::new(coords), hash: Arc::new(hash), stride: x.stride * 2, feats: Arc::new(y), channels: x.channels });
                }
                (Node::UnionAdd { a, b }, _) => {
                    let (a, b) = (get(&values, *a)?, get(&values, *b)?);
                    let (u, hash) = kmap::union(&a.coords, &b.coords);
                    let place = |rows: &[u32]| {
                        let mut pos = vec![-1i32; u.coords.len()];
                        for (i, r) in rows.iter().enumerate() {
                            pos[*r as usize] = i as i32;
                        }
                        pos
                    };
                    let (ia, ib) = (place(&u.a_rows), place(&u.b_rows));
                    let y = self.gather_add(&mut enc, &mut keep, &a.feats, &ia, Some((&b.feats, &ib)), a.channels, false)?;
                    values[id] = Some(GpuSparse { coords: Arc::new(u.coords), hash: Arc::new(hash), stride: a.stride, feats: Arc::new(y), channels: a.channels });
                }
                (Node::Prune { x, by, keep: max_keep }, _) => {
                    let x = get(&values, *x)?;
                    if x.coords.len() <= *max_keep {
                        values[id] = Some(x);
                        continue;
                    }
                    let h = &heads[by];
                    let (parent_coords, parent_cls) = match &h.pruning_cls {
                        Some((c, l)) => (c, l),
                        None => (&h.coords, &h.cls),
                    };
                    let classes = self.graph.config.classes.len().max(1);
                    let parent_scores: Vec<f32> = parent_cls.chunks(classes).map(|c| c.iter().copied().fold(f32::NEG_INFINITY, f32::max)).collect();
                    let parents = CoordHash::from_coords(parent_coords);
                    let s = h.stride;
                    let scores: Vec<f32> = x.coords.iter().map(|c| parents.get(c.map(|v| v.div_euclid(s) * s)).map_or(f32::NEG_INFINITY, |i| parent_scores[i as usize])).collect();
                    let rows = kmap::prune_rows(&scores, f32::NEG_INFINITY, *max_keep);
                    let coords: Vec<Coord> = rows.iter().map(|r| x.coords[*r as usize]).collect();
                    let ia: Vec<i32> = rows.iter().map(|r| *r as i32).collect();
                    let y = self.gather_add(&mut enc, &mut keep, &x.feats, &ia, None, x.channels, false)?;
                    let hash = CoordHash::from_coords(&coords);
                    values[id] = Some(GpuSparse { coords: Arc::new(coords), hash: Arc::new(hash), stride: x.stride, feats: Arc::new(y), channels: x.channels });
                }
                (Node::Head { x, level }, _) => {
                    let x = get(&values, *x)?;
                    let classes = self.graph.config.classes.len();
                    let w = &self.heads[*level];
                    let mut outs = Vec::new();
                    for (i, c_out) in [classes, 1, 6, 1].into_iter().enumerate() {
                        let y = self.conv(&mut enc, &mut keep, &x, Kernel::One, x.channels, c_out, &w[i], 0, None)?;
                        outs.push((y, c_out));
                    }
                    // Read back: everything, or the survivors only (plus the class logits a
                    // later pruning needs). Reading submits what is queued.
                    let n = x.coords.len();
                    let fresh = |enc: &mut wgpu::CommandEncoder| std::mem::replace(enc, ctx.device.create_command_encoder(&Default::default()));
                    let head = match survivors {
                        None => {
                            let mut host = Vec::new();
                            for (y, c_out) in &outs {
                                host.push(ctx.read(fresh(&mut enc), &y.feats, n * c_out)?);
                            }
                            let occ = host.pop().expect("4 outputs");
                            let reg = host.pop().expect("4 outputs");
                            let ctr = host.pop().expect("4 outputs");
                            let cls = host.pop().expect("4 outputs");
                            GpuHead { coords: x.coords.to_vec(), stride: x.stride, cls, ctr, reg, occ, pruning_cls: None }
                        }
                        Some(threshold) => {
                            let stride = classes + 9;
                            let count = ctx.upload("count", &[0u8; 4])?;
                            let out = ctx.output("survivors", n * stride)?;
                            // Slightly below the threshold: the host applies the exact one.
                            let params = ctx.uniform(&[n as u32, classes as u32, ((threshold as f32) * (1.0 - 1e-5)).to_bits(), 0]);
                            ctx.dispatch(&mut enc, &ctx.select, &[&outs[0].0.feats, &outs[1].0.feats, &outs[2].0.feats, &outs[3].0.feats, &count, &out, &params], n)?;
                            let m = ctx.read(fresh(&mut enc), &count, 1)?[0].to_bits() as usize;
                            let mut rows: Vec<Vec<f32>> = ctx.read(fresh(&mut enc), &out, m * stride)?.chunks(stride).map(<[f32]>::to_vec).collect();
                            rows.sort_by_key(|r| r[0].to_bits());
                            let mut h = GpuHead { coords: Vec::with_capacity(m), stride: x.stride, cls: vec![], ctr: vec![], reg: vec![], occ: vec![], pruning_cls: None };
                            for r in &rows {
                                h.coords.push(x.coords[r[0].to_bits() as usize]);
                                h.cls.extend_from_slice(&r[1..1 + classes]);
                                h.ctr.push(r[1 + classes]);
                                h.reg.extend_from_slice(&r[2 + classes..8 + classes]);
                                h.occ.push(r[8 + classes]);
                            }
                            if prune_sources.contains(&id) {
                                h.pruning_cls = Some((x.coords.to_vec(), ctx.read(fresh(&mut enc), &outs[0].0.feats, n * classes)?));
                            }
                            keep.extend([count, out, params]);
                            h
                        }
                    };
                    for b in keep.drain(..) {
                        if b.usage().contains(wgpu::BufferUsages::STORAGE) {
                            ctx.give(b);
                        }
                    }
                    for (y, _) in outs {
                        if let Ok(b) = Arc::try_unwrap(y.feats) {
                            ctx.give(b);
                        }
                    }
                    heads.insert(id, head);
                    values[id] = Some(x);
                }
                (node, plan) => bail!("graph node {id} ({node:?}) has an unexpected plan {}", if plan == Plan::Other { "other" } else { "fused" }),
            }
        }
        // Every feature buffer goes back to the pool (all work has completed: the last head
        // waited for its readback).
        // (A tensor stored at several node ids unwraps at its last reference.)
        for b in keep.drain(..) {
            if b.usage().contains(wgpu::BufferUsages::STORAGE) {
                ctx.give(b);
            }
        }
        for v in values.into_iter().flatten() {
            if let Ok(b) = Arc::try_unwrap(v.feats) {
                ctx.give(b);
            }
        }
        Ok(self.graph.heads.iter().map(|h| heads.remove(h).expect("every head ran")).collect())
    }

    /// Points (m) with colours (0..1) to detections, as `CpuModel::detect`.
    pub fn detect(&self, xyz: &[[f32; 3]], rgb: &[[f32; 3]], params: &DetectParams) -> Result<Vec<Detection>> {
        let voxels = voxelize(xyz, rgb, self.graph.config.voxel_size);
        if voxels.coords.is_empty() {
            return Ok(Vec::new());
        }
        let heads = self.run(&voxels, Some(params.score_threshold))?;
        let classes = self.graph.config.classes.len();
        let levels: Vec<LevelOutput<'_>> = heads.iter().map(|h| LevelOutput { coords: &h.coords, stride: h.stride, cls: &h.cls, classes, ctr: &h.ctr, reg: &h.reg, occ: &h.occ }).collect();
        Ok(decode(&levels, self.graph.config.voxel_size, params))
    }
}

fn inputs(node: &Node) -> Vec<usize> {
    match node {
        Node::Input => vec![],
        Node::Conv { x, .. } | Node::BatchNorm { x, .. } | Node::Relu { x } | Node::Elu { x } | Node::MaxPool { x } | Node::Head { x, .. } => vec![*x],
        Node::Add { a, b } | Node::UnionAdd { a, b } => vec![*a, *b],
        Node::Prune { x, by, .. } => vec![*x, *by],
    }
}
