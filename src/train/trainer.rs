//! The training loop: AdamW, gradient clipping, augmentation, per-epoch validation AP,
//! checkpoints (written atomically) and a loss curve.

use std::path::Path;

use candle_core::backprop::GradStore;
use rand::SeedableRng;

use super::assign::{assign, AssignParams};
use super::data::{augment, Augment, Scan};
use super::loss::{scan_loss, LossTerms, QualityTarget};
use super::optim::{state_path, AdamW, AdamWState};
use crate::eval::{evaluate, ScanResult, Scored, Truth};
use crate::geometry::boxes::Box3;
use crate::infer::cpu::{BnStats, CpuModel};
use crate::infer::decode::location;
use crate::infer::DetectParams;
use crate::sparse::voxelize;

#[derive(Debug, Clone)]
pub struct TrainOptions {
    pub epochs: usize,
    pub lr: f64,
    pub weight_decay: f64,
    /// Scans per optimiser step.
    pub batch: usize,
    pub seed: u64,
    pub clip_norm: f64,
    pub with_occlusion: bool,
    /// The centerness head's target (see `QualityTarget`).
    pub quality: QualityTarget,
    pub augment: Augment,
    pub assign: AssignParams,
    /// Learning rate ×0.1 after these fractions of the epochs (FCAF3D: 8/12 and 11/12).
    pub lr_steps: [f64; 2],
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions {
            epochs: 12,
            lr: 1e-3,
            weight_decay: 1e-4,
            batch: 2,
            seed: 0,
            clip_norm: 10.0,
            with_occlusion: true,
            quality: QualityTarget::Centerness,
            augment: Augment::default(),
            assign: AssignParams::default(),
            lr_steps: [8.0 / 12.0, 11.0 / 12.0],
        }
    }
}

#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct EpochRecord {
    pub epoch: usize,
    pub loss: f64,
    pub terms: LossTerms,
    pub val_ap25: f64,
    pub val_ap50: f64,
    pub val_ar25: f64,
    pub seconds: f64,
}

type Result<T> = std::result::Result<T, candle_core::Error>;

/// One scan's loss (a tensor, so autograd can run), its terms and its batch-norm statistics.
pub fn scan_loss_of(model: &CpuModel, scan: &Scan, opts: &TrainOptions) -> Result<(candle_core::Tensor, LossTerms, BnStats)> {
    let cfg = &model.graph.config;
    let voxels = voxelize(&scan.xyz, &scan.rgb, cfg.voxel_size);
    let (heads, bn) = model.forward_deferred(&voxels, true)?;
    let locations: Vec<Vec<[f64; 3]>> = heads.iter().map(|h| h.coords.iter().map(|c| location(*c, h.stride, cfg.voxel_size)).collect()).collect();
    let targets = assign(&locations, &scan.boxes, &opts.assign);
    let (loss, terms) = scan_loss(&heads, &targets, &scan.boxes, cfg.voxel_size, cfg.classes.len(), opts.with_occlusion, opts.quality)?;
    Ok((loss, terms, bn))
}

/// One optimiser step's work over a batch: the mean loss over the scans, its terms and its
/// gradients. The scans run in parallel (forward and backward each; the CPU executor's
/// sparse ops are single-threaded), their gradients are summed and their batch-norm
/// statistics applied in batch order, so a run does not depend on the thread count.
pub fn batch_step(model: &CpuModel, scans: &[Scan], opts: &TrainOptions) -> Result<(f64, LossTerms, GradStore)> {
    use rayon::prelude::*;
    let n = scans.len() as f64;
    let parts: Vec<Result<(f64, LossTerms, GradStore, BnStats)>> = scans
        .par_iter()
        .map(|scan| {
            let (loss, terms, bn) = scan_loss_of(model, scan, opts)?;
            let loss = (loss / n)?;
            let value = loss.to_scalar::<f32>()? as f64;
            Ok((value, terms, loss.backward()?, bn))
        })
        .collect();
    let (mut value, mut terms, mut grads) = (0.0, LossTerms::default(), None::<GradStore>);
    for part in parts {
        let (v, t, g, bn) = part?;
        value += v;
        terms.add_weighted(&t, 1.0 / n);
        model.update_running(&bn)?;
        match grads.as_mut() {
            None => grads = Some(g),
            Some(acc) => add_grads(acc, &g, model)?,
        }
    }
    let grads = grads.ok_or_else(|| candle_core::Error::msg("a batch has at least one scan"))?;
    Ok((value, terms, grads))
}

/// `acc += g`, per trained variable.
fn add_grads(acc: &mut GradStore, g: &GradStore, model: &CpuModel) -> Result<()> {
    for var in model.vars.values() {
        if let Some(b) = g.get(var.as_tensor()) {
            let sum = match acc.get(var.as_tensor()) {
                Some(a) => (a + b)?,
                None => b.clone(),
            };
            acc.insert(var.as_tensor(), sum);
        }
    }
    Ok(())
}

fn clip(grads: &mut GradStore, vars: &[candle_core::Var], max_norm: f64) -> Result<f64> {
    let mut sq = 0.0f64;
    for v in vars {
        if let Some(g) = grads.get(v.as_tensor()) {
            sq += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
        }
    }
    let norm = sq.sqrt();
    if norm > max_norm && norm.is_finite() {
        let s = max_norm / norm;
        for v in vars {
            if let Some(g) = grads.get(v.as_tensor()) {
                let scaled = (g * s)?;
                grads.insert(v.as_tensor(), scaled);
            }
        }
    }
    Ok(norm)
}

/// Fruits with fewer points than this are "difficult" in evaluation (see `eval`).
pub const MIN_EVAL_POINTS: u32 = 10;

/// Detections of every scan against its boxes, as metric input.
pub fn evaluate_model(model: &CpuModel, scans: &[Scan], params: &DetectParams) -> Result<Vec<ScanResult>> {
    use rayon::prelude::*;
    scans
        .par_iter()
        .map(|s| {
            let dets = model.detect(&s.xyz, &s.rgb, params)?;
            Ok(ScanResult {
                detections: dets.iter().map(|d| Scored { bbox: d.bbox(), score: d.score, diameter: d.diameter, class: d.class }).collect(),
                truth: s
                    .boxes
                    .iter()
                    .map(|b| Truth { bbox: Box3::from_center_size(b.center, b.size), diameter: (b.size[0] + b.size[1] + b.size[2]) / 3.0, ignore: b.num_points < MIN_EVAL_POINTS, class: b.class })
                    .collect(),
            })
        })
        .collect()
}

/// The learning rate's factor in `epoch` (from 0) of `epochs`: ×0.1 after the first step,
/// ×0.01 after the second (fractions of the epochs).
pub fn lr_factor(epoch: usize, epochs: usize, steps: [f64; 2]) -> f64 {
    let frac = epoch as f64 / epochs as f64;
    if frac >= steps[1] { 0.01 } else if frac >= steps[0] { 0.1 } else { 1.0 }
}

/// One epoch's batches: the set shuffled, then each scan augmented as its batch comes, in
/// order, so the random stream does not depend on threads. The only draws an epoch makes, so
/// a resumed run makes the earlier epochs' by running this and dropping the batches.
fn epoch_batches<'a>(train_set: &'a [Scan], opts: &'a TrainOptions, rng: &'a mut rand_chacha::ChaCha8Rng) -> impl Iterator<Item = Vec<Scan>> + 'a {
    let mut order: Vec<usize> = (0..train_set.len()).collect();
    rand::seq::SliceRandom::shuffle(order.as_mut_slice(), rng);
    let batch = opts.batch.max(1);
    (0..order.len().div_ceil(batch)).map(move |k| order[k * batch..((k + 1) * batch).min(order.len())].iter().map(|i| augment(&train_set[*i], &opts.augment, rng)).collect())
}

/// Trains `model` for `opts.epochs` from `start_epoch`, saving `out` after every epoch and the
/// optimiser's state beside it ([`state_path`]); a resumed run passes the state it saved.
/// `on_step(epoch, step, steps, loss)` reports progress.
pub fn train(
    model: &CpuModel,
    train_set: &[Scan],
    val_set: &[Scan],
    opts: &TrainOptions,
    start_epoch: usize,
    optimizer_state: Option<&AdamWState>,
    out: &Path,
    provenance: &std::collections::BTreeMap<String, String>,
    mut on_step: impl FnMut(usize, usize, usize, f64),
    mut on_epoch: impl FnMut(&EpochRecord),
) -> std::result::Result<Vec<EpochRecord>, String> {
    let e = |x: candle_core::Error| x.to_string();
    let vars = model.trainable();
    let mut opt = AdamW::new(model.trainable_named(), opts.lr, opts.weight_decay).map_err(e)?;
    if let Some(state) = optimizer_state {
        opt.restore(state).map_err(|x| format!("{}: {x}", state_path(out).display()))?;
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(opts.seed);
    let mut history = Vec::new();
    let steps = train_set.len().div_ceil(opts.batch.max(1));
    // A resumed run draws the shuffles and augmentations the uninterrupted run would have:
    // the earlier epochs' draws are made again and dropped. With the optimiser's state it then
    // takes the steps that run would have.
    for _ in 0..start_epoch {
        epoch_batches(train_set, opts, &mut rng).for_each(drop);
    }
    for epoch in start_epoch..opts.epochs {
        let started = std::time::Instant::now();
        opt.lr = opts.lr * lr_factor(epoch, opts.epochs, opts.lr_steps);
        let (mut sum, mut terms) = (0.0, LossTerms::default());
        for (step, scans) in epoch_batches(train_set, opts, &mut rng).enumerate() {
            let (value, t, mut grads) = batch_step(model, &scans, opts).map_err(e)?;
            if !value.is_finite() {
                return Err(format!("epoch {epoch} step {step}: the loss is not finite ({value}); lower --lr"));
            }
            let norm = clip(&mut grads, &vars, opts.clip_norm).map_err(e)?;
            if !norm.is_finite() {
                return Err(format!("epoch {epoch} step {step}: the gradient norm is not finite ({norm}); no step taken, the last checkpoint kept; lower --lr"));
            }
            opt.step(&grads).map_err(e)?;
            sum += value;
            terms.add_weighted(&t, 1.0 / steps as f64);
            on_step(epoch, step + 1, steps, value);
        }
        // Without a validation set the figures are NaN (null in the file), not a score of 0.
        let (val_ap25, val_ap50, val_ar25) = if val_set.is_empty() {
            (f64::NAN, f64::NAN, f64::NAN)
        } else {
            let results = evaluate_model(model, val_set, &DetectParams::for_evaluation()).map_err(e)?;
            let (m25, m50) = (evaluate(&results, 0.25), evaluate(&results, 0.5));
            (m25.ap, m50.ap, m25.ar)
        };
        let record = EpochRecord { epoch: epoch + 1, loss: sum / steps as f64, terms, val_ap25, val_ap50, val_ar25, seconds: started.elapsed().as_secs_f64() };
        let mut prov = provenance.clone();
        prov.insert("epochs_done".into(), (epoch + 1).to_string());
        prov.insert("history".into(), serde_json::to_string(&history.iter().chain(std::iter::once(&record)).collect::<Vec<_>>()).unwrap_or_default());
        // The optimiser's state written beside the weights, put in place after them: a stop
        // in between leaves the new state pending (`.tmp`), which a resume takes when its
        // fingerprint is the checkpoint's.
        let weights = model.to_weights(prov).map_err(e)?;
        let pending = opt.state(weights.fingerprint()).map_err(e)?.save_pending(&state_path(out))?;
        weights.save(out).map_err(|x| x.to_string())?;
        std::fs::rename(&pending, state_path(out)).map_err(|x| format!("{}: {x}", state_path(out).display()))?;
        on_epoch(&record);
        history.push(record);
    }
    Ok(history)
}
