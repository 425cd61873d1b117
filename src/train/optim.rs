//! AdamW with decoupled weight decay, step for step candle-nn's (the same operations in the
//! same order, so the same numbers), but with its moments and step count readable and
//! restorable: candle keeps them private, and a training run resumed from a checkpoint with
//! the moments at zero takes different steps from the run that was not stopped.
//!
//! The state is saved beside the checkpoint (`W.optimizer.safetensors`) with the fingerprint of
//! the weights it belongs to, so a resume uses it only with those weights.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};

type Result<T> = std::result::Result<T, candle_core::Error>;

const FORMAT_KEY: &str = "ff3d.format";
const FORMAT: &str = "ff3d-optimizer-1";
const STEP_KEY: &str = "step";
const WEIGHTS_KEY: &str = "weights_crc32";

struct Slot {
    name: String,
    var: Var,
    m: Tensor,
    v: Tensor,
}

pub struct AdamW {
    slots: Vec<Slot>,
    step: usize,
    pub lr: f64,
    pub weight_decay: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
}

/// The moments and step count of an optimiser, as saved.
#[derive(Debug, Clone, PartialEq)]
pub struct AdamWState {
    pub step: usize,
    /// Per variable name: first and second moment, flattened, with the shape.
    pub moments: BTreeMap<String, (Vec<usize>, Vec<f32>, Vec<f32>)>,
    /// CRC-32 of the weights this state was saved with ([`crate::model::weights::Weights::fingerprint`]).
    pub weights_crc32: u32,
}

impl AdamW {
    /// candle-nn's defaults for the betas and epsilon (0.9, 0.999, 1e-8).
    pub fn new(vars: Vec<(String, Var)>, lr: f64, weight_decay: f64) -> Result<Self> {
        let slots = vars
            .into_iter()
            .map(|(name, var)| Ok(Slot { m: var.zeros_like()?, v: var.zeros_like()?, name, var }))
            .collect::<Result<Vec<_>>>()?;
        Ok(AdamW { slots, step: 0, lr, weight_decay, beta1: 0.9, beta2: 0.999, eps: 1e-8 })
    }

    /// One step over the variables that have a gradient.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step += 1;
        let (lr, beta1, beta2) = (self.lr, self.beta1, self.beta2);
        let scale_m = 1.0 / (1.0 - beta1.powi(self.step as i32));
        let scale_v = 1.0 / (1.0 - beta2.powi(self.step as i32));
        for slot in &mut self.slots {
            // candle's gradient of a variable still records the ops that made it, down to the
            // step's forward pass: kept in the moments, every step's graph would stay alive
            // (1 GB a step of the compact model on a 90 000-point scan).
            let Some(g) = grads.get(slot.var.as_tensor()).map(Tensor::detach) else { continue };
            let g = &g;
            let m = ((&slot.m * beta1)? + (g * (1.0 - beta1))?)?;
            let v = ((&slot.v * beta2)? + (g.sqr()? * (1.0 - beta2))?)?;
            let decayed = (slot.var.as_tensor() * (1.0 - lr * self.weight_decay))?;
            let adjusted = ((&m * scale_m)? / ((&v * scale_v)?.sqrt()? + self.eps)?)?;
            slot.var.set(&(decayed - (adjusted * lr)?)?)?;
            (slot.m, slot.v) = (m, v);
        }
        Ok(())
    }

    pub fn state(&self, weights_crc32: u32) -> Result<AdamWState> {
        let mut moments = BTreeMap::new();
        for s in &self.slots {
            let flat = |t: &Tensor| t.flatten_all()?.to_vec1::<f32>();
            moments.insert(s.name.clone(), (s.m.dims().to_vec(), flat(&s.m)?, flat(&s.v)?));
        }
        Ok(AdamWState { step: self.step, moments, weights_crc32 })
    }

    /// Takes a saved state's moments: every variable's, with its shape, or an error naming the
    /// first that does not fit (nothing is changed then).
    pub fn restore(&mut self, state: &AdamWState) -> std::result::Result<(), String> {
        let mut taken = Vec::with_capacity(self.slots.len());
        for s in &self.slots {
            let (shape, m, v) = state.moments.get(&s.name).ok_or_else(|| format!("no moments for '{}'", s.name))?;
            if shape.as_slice() != s.var.dims() {
                return Err(format!("'{}' has moments of shape {shape:?}, the model {:?}", s.name, s.var.dims()));
            }
            let t = |d: &[f32]| Tensor::from_slice(d, shape.as_slice(), s.var.device()).map_err(|e| e.to_string());
            taken.push((t(m)?, t(v)?));
        }
        if let Some(extra) = state.moments.keys().find(|n| !self.slots.iter().any(|s| &s.name == *n)) {
            return Err(format!("moments for '{extra}', which the model does not have"));
        }
        for (s, (m, v)) in self.slots.iter_mut().zip(taken) {
            (s.m, s.v) = (m, v);
        }
        self.step = state.step;
        Ok(())
    }
}

/// Where a checkpoint's optimiser state is kept: `W.safetensors` → `W.optimizer.safetensors`.
pub fn state_path(checkpoint: &Path) -> PathBuf {
    checkpoint.with_extension("optimizer.safetensors")
}

/// Where a state waits, written, until its checkpoint is in place (as
/// [`crate::model::weights::write_pending`] names it).
pub fn pending_path(state: &Path) -> PathBuf {
    state.with_extension("safetensors.tmp")
}

impl AdamWState {
    /// Written then renamed, as the checkpoints are.
    pub fn save(&self, path: &Path) -> std::result::Result<(), String> {
        let tmp = self.save_pending(path)?;
        std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Written and flushed to [`pending_path`], for the caller to rename into `path` once the
    /// checkpoint it belongs to is in place.
    pub fn save_pending(&self, path: &Path) -> std::result::Result<PathBuf, String> {
        let tensors: Vec<(String, Vec<usize>, &[f32])> = self
            .moments
            .iter()
            .flat_map(|(n, (shape, m, v))| [(format!("m.{n}"), shape.clone(), m.as_slice()), (format!("v.{n}"), shape.clone(), v.as_slice())])
            .collect();
        let meta: HashMap<String, String> =
            [(FORMAT_KEY.to_string(), FORMAT.to_string()), (STEP_KEY.into(), self.step.to_string()), (WEIGHTS_KEY.into(), format!("{:08x}", self.weights_crc32))].into();
        crate::model::weights::write_pending(path, &tensors, meta).map_err(|e| format!("{}: {e}", path.display()))
    }

    pub fn load(path: &Path) -> std::result::Result<AdamWState, String> {
        let err = |e: String| format!("{}: {e}", path.display());
        let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
        let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| err(format!("not a safetensors file: {e}")))?;
        let meta = meta.metadata().clone().unwrap_or_default();
        if meta.get(FORMAT_KEY).map(String::as_str) != Some(FORMAT) {
            return Err(err(format!("not an ff3d optimiser state (no '{FORMAT_KEY}: {FORMAT}')")));
        }
        let step = meta.get(STEP_KEY).and_then(|s| s.parse().ok()).ok_or_else(|| err(format!("no '{STEP_KEY}'")))?;
        let weights_crc32 = meta.get(WEIGHTS_KEY).and_then(|s| u32::from_str_radix(s, 16).ok()).ok_or_else(|| err(format!("no '{WEIGHTS_KEY}'")))?;
        let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| err(format!("not a safetensors file: {e}")))?;
        let mut moments: BTreeMap<String, (Vec<usize>, Vec<f32>, Vec<f32>)> = BTreeMap::new();
        for (name, view) in st.tensors() {
            let (kind, var) = name.split_once('.').filter(|(k, _)| *k == "m" || *k == "v").ok_or_else(|| err(format!("tensor '{name}' is neither m.* nor v.*")))?;
            if view.dtype() != safetensors::Dtype::F32 {
                return Err(err(format!("tensor '{name}' is {:?}, expected F32", view.dtype())));
            }
            let data: Vec<f32> = view.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
            let entry = moments.entry(var.to_string()).or_insert_with(|| (view.shape().to_vec(), Vec::new(), Vec::new()));
            if entry.0 != view.shape() {
                return Err(err(format!("'{var}': m and v have different shapes")));
            }
            if kind == "m" { entry.1 = data } else { entry.2 = data }
        }
        if let Some((name, _)) = moments.iter().find(|(_, (_, m, v))| m.len() != v.len()) {
            return Err(err(format!("'{name}' has one moment and not the other")));
        }
        Ok(AdamWState { step, moments, weights_crc32 })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use candle_nn::Optimizer;

    /// The same numbers as candle-nn's AdamW, and a state saved, loaded and restored into a
    /// fresh optimiser goes on as the one that was not stopped.
    #[test]
    fn matches_candle_and_resumes_exactly() {
        let dev = Device::Cpu;
        let a = Tensor::rand(-1f32, 1f32, (3, 4), &dev).unwrap();
        let b = Tensor::rand(-1f32, 1f32, (5,), &dev).unwrap();
        let ours_vars: Vec<(String, Var)> = vec![("a".into(), Var::from_tensor(&a).unwrap()), ("b".into(), Var::from_tensor(&b).unwrap())];
        let theirs_vars: Vec<Var> = ours_vars.iter().map(|(_, v)| Var::from_tensor(&v.as_tensor().copy().unwrap()).unwrap()).collect();
        let resumed_vars: Vec<(String, Var)> = ours_vars.iter().map(|(n, v)| (n.clone(), Var::from_tensor(&v.as_tensor().copy().unwrap()).unwrap())).collect();
        let mut ours = AdamW::new(ours_vars.clone(), 0.01, 0.05).unwrap();
        let mut theirs = candle_nn::AdamW::new(theirs_vars.clone(), candle_nn::ParamsAdamW { lr: 0.01, weight_decay: 0.05, ..Default::default() }).unwrap();
        let mut resumed = AdamW::new(resumed_vars.clone(), 0.01, 0.05).unwrap();
        // A loss whose gradient changes with the weights: sum of x³ · t.
        let loss = |v: &Var, t: &Tensor| v.as_tensor().powf(3.0).unwrap().broadcast_mul(t).unwrap().sum_all().unwrap();
        let targets: Vec<Tensor> = ours_vars.iter().map(|(_, v)| Tensor::rand(-1f32, 1f32, v.dims(), &dev).unwrap()).collect();
        let grads_of = |vars: &[Var]| {
            let total = vars.iter().zip(&targets).map(|(v, t)| loss(v, t)).reduce(|a, b| (a + b).unwrap()).unwrap();
            total.backward().unwrap()
        };
        let dir = std::env::temp_dir().join(format!("ff3d-adamw-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let saved = dir.join("w.optimizer.safetensors");
        for step in 0..6 {
            if step == 3 {
                // Stop and resume: the weights as they are, the moments from the file.
                ours.state(0xdead_beef).unwrap().save(&saved).unwrap();
                for ((_, r), (_, o)) in resumed_vars.iter().zip(&ours_vars) {
                    r.set(o.as_tensor()).unwrap();
                }
                let state = AdamWState::load(&saved).unwrap();
                assert_eq!(state, ours.state(0xdead_beef).unwrap());
                resumed.restore(&state).unwrap();
            }
            let plain: Vec<Var> = ours_vars.iter().map(|(_, v)| v.clone()).collect();
            ours.step(&grads_of(&plain)).unwrap();
            theirs.step(&grads_of(&theirs_vars)).unwrap();
            if step >= 3 {
                let r: Vec<Var> = resumed_vars.iter().map(|(_, v)| v.clone()).collect();
                resumed.step(&grads_of(&r)).unwrap();
            }
        }
        // The moments hold values, not the graphs of the steps that made them (which would
        // keep every step's forward pass in memory).
        for opt in [&ours, &resumed] {
            assert!(opt.slots.iter().all(|s| !s.m.track_op() && !s.v.track_op()), "a moment records ops");
        }
        for (((_, o), t), (_, r)) in ours_vars.iter().zip(&theirs_vars).zip(&resumed_vars) {
            let flat = |x: &Var| x.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap();
            assert_eq!(flat(o), flat(t), "ours and candle-nn's AdamW");
            assert_eq!(flat(o), flat(r), "the resumed optimiser");
        }
        // A state that does not fit the model is refused by name, changing nothing.
        let mut state = ours.state(0).unwrap();
        state.moments.get_mut("b").unwrap().0 = vec![6];
        let before = resumed.state(0).unwrap();
        assert!(resumed.restore(&state).unwrap_err().contains("'b'"));
        assert_eq!(resumed.state(0).unwrap(), before);
        state.moments.remove("b");
        assert!(resumed.restore(&state).unwrap_err().contains("no moments for 'b'"));
        std::fs::write(&saved, b"not a file").unwrap();
        assert!(AdamWState::load(&saved).unwrap_err().contains("not a safetensors file"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
