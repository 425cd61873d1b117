//! The FF3D loss (paper eq. 1): focal classification, DIoU box regression, centerness BCE
//! and occlusion L1, each summed and divided by the number of positives.
//!
//! The centerness head's BCE target is the paper's centerness of the location in its box, or
//! (`QualityTarget::Iou`) the IoU of the box the location predicts with its ground truth, so
//! that the score cls × ctr ranks a fruit's locations by how well their boxes fit.

use candle_core::{Tensor, D};

use super::assign::{centerness, face_distances, LevelTargets};
use super::data::GtBox;
use crate::infer::cpu::HeadOut;
use crate::geometry::boxes::{iou, Box3};
use crate::infer::decode::{box_from_distances, location};

type Result<T> = std::result::Result<T, candle_core::Error>;

pub const FOCAL_ALPHA: f64 = 0.25;
pub const FOCAL_GAMMA: f64 = 2.0;

/// log(1 + eᵡ), stable.
pub fn softplus(x: &Tensor) -> Result<Tensor> {
    x.relu()? + (x.abs()?.neg()?.exp()? + 1.0)?.log()?
}

/// Sigmoid focal loss, summed: −α t (1−p)^γ log p − (1−α)(1−t) p^γ log(1−p).
pub fn focal_loss(logits: &Tensor, targets: &Tensor) -> Result<Tensor> {
    let p = candle_nn::ops::sigmoid(logits)?;
    let log_p = softplus(&logits.neg()?)?.neg()?;
    let log_1mp = softplus(logits)?.neg()?;
    let pos = (targets * FOCAL_ALPHA)?.mul(&(p.affine(-1.0, 1.0)?.powf(FOCAL_GAMMA)?))?.mul(&log_p)?;
    let neg = (targets.affine(-1.0, 1.0)? * (1.0 - FOCAL_ALPHA))?.mul(&p.powf(FOCAL_GAMMA)?)?.mul(&log_1mp)?;
    (pos + neg)?.neg()?.sum_all()
}

/// Binary cross-entropy with logits, summed: softplus(x) − x·t.
pub fn bce_with_logits(logits: &Tensor, targets: &Tensor) -> Result<Tensor> {
    (softplus(logits)? - logits.mul(targets)?)?.sum_all()
}

/// Σ H(t), the entropy of soft targets: the least value BCE can take. The centerness term is
/// reported as BCE − H(t) (a KL divergence: same gradients, 0 at the optimum).
pub fn target_entropy(targets: &[f32]) -> f64 {
    targets
        .iter()
        .map(|&t| {
            let t = t.clamp(1e-7, 1.0 - 1e-7) as f64;
            -(t * t.ln() + (1.0 - t) * (1.0 - t).ln())
        })
        .sum()
}

/// Product over the last axis of a [n, 3] tensor.
fn prod3(x: &Tensor) -> Result<Tensor> {
    let a = x.narrow(1, 0, 1)?;
    let b = x.narrow(1, 1, 1)?;
    let c = x.narrow(1, 2, 1)?;
    (a * b)?.mul(&c)?.squeeze(1)
}

/// 1 − DIoU of predicted boxes (location ± unit·exp(reg)) against target boxes, summed.
/// `loc`, `gt_min`, `gt_max`: [n, 3]; `reg`: [n, 6] log distances [x-, x+, y-, y+, z-, z+];
/// `unit`: [n, 1], each location's level spacing (m).
pub fn diou_loss(loc: &Tensor, reg: &Tensor, unit: &Tensor, gt_min: &Tensor, gt_max: &Tensor) -> Result<Tensor> {
    let d = reg.clamp(-20.0, 5.0)?.exp()?.broadcast_mul(unit)?;
    let n = d.dim(0)?;
    let d = d.reshape((n, 3, 2))?;
    let minus = d.narrow(2, 0, 1)?.squeeze(2)?;
    let plus = d.narrow(2, 1, 1)?.squeeze(2)?;
    let p_min = (loc - minus)?;
    let p_max = (loc + plus)?;
    let inter = prod3(&(p_max.minimum(gt_max)? - p_min.maximum(gt_min)?)?.relu()?)?;
    let vol_p = prod3(&(&p_max - &p_min)?)?;
    let vol_g = prod3(&(gt_max - gt_min)?)?;
    let union = ((vol_p + vol_g)? - &inter)?;
    let iou = inter.div(&(union + 1e-12)?)?;
    let c_p = ((&p_min + &p_max)? * 0.5)?;
    let c_g = ((gt_min + gt_max)? * 0.5)?;
    let rho2 = (c_p - c_g)?.sqr()?.sum(D::Minus1)?;
    let c2 = (p_max.maximum(gt_max)? - p_min.minimum(gt_min)?)?.sqr()?.sum(D::Minus1)?;
    let diou = (iou - rho2.div(&(c2 + 1e-12)?)?)?;
    diou.affine(-1.0, 1.0)?.sum_all()
}

/// What the centerness head learns to predict for a positive location.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
pub enum QualityTarget {
    /// FCOS / FCAF3D: √(Π min/max) of the location's face distances to its box.
    #[default]
    Centerness,
    /// The IoU of the location's predicted box with its box (no gradient through the box).
    /// The paper's centerness only knows where a location sits, not whether its box is right;
    /// a fruit owns several locations and the score picks which one survives NMS.
    Iou,
}

/// The centerness head's target for a positive at `loc` (m) with log face distances `reg`
/// in units of its level spacing `unit` (m), assigned to `truth`.
pub fn quality_target(quality: QualityTarget, loc: [f64; 3], reg: &[f32], unit: f64, truth: &GtBox) -> f64 {
    match quality {
        QualityTarget::Centerness => centerness(&face_distances(loc, truth)),
        QualityTarget::Iou => iou(&box_from_distances(loc, reg, unit), &Box3::from_center_size(truth.center, truth.size)),
    }
}

/// The loss terms of one scan, each already divided by max(n_pos, 1).
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct LossTerms {
    pub cls: f64,
    pub reg: f64,
    pub ctr: f64,
    pub occ: f64,
    pub positives: usize,
}

impl LossTerms {
    /// Adds `weight` × `other`'s terms (a batch or epoch mean) and all its positives.
    pub fn add_weighted(&mut self, other: &LossTerms, weight: f64) {
        self.cls += other.cls * weight;
        self.reg += other.reg * weight;
        self.ctr += other.ctr * weight;
        self.occ += other.occ * weight;
        self.positives += other.positives;
    }
}

/// The total loss tensor and its terms. `with_occlusion: false` trains plain FCAF3D.
pub fn scan_loss(heads: &[HeadOut], targets: &[LevelTargets], boxes: &[GtBox], voxel_size: f32, classes: usize, with_occlusion: bool, quality: QualityTarget) -> Result<(Tensor, LossTerms)> {
    let device = heads[0].cls.device().clone();
    let mut total_cls = Tensor::zeros((), candle_core::DType::F32, &device)?;
    let mut pos_rows: Vec<(usize, u32, usize)> = Vec::new(); // (level, row, box)
    for (l, (h, t)) in heads.iter().zip(targets).enumerate() {
        let n = h.coords.len();
        let mut onehot = vec![0f32; n * classes];
        for i in 0..n {
            if t.labels[i] >= 0 {
                onehot[i * classes + t.labels[i] as usize] = 1.0;
                pos_rows.push((l, i as u32, t.boxes[i] as usize));
            }
        }
        let target = Tensor::from_vec(onehot, (n, classes), &device)?;
        total_cls = (total_cls + focal_loss(&h.cls, &target)?)?;
    }
    let n_pos = pos_rows.len();
    let norm = n_pos.max(1) as f64;
    let mut terms = LossTerms { positives: n_pos, ..Default::default() };
    let cls = (total_cls / norm)?;
    terms.cls = cls.to_scalar::<f32>()? as f64;
    if n_pos == 0 {
        return Ok((cls, terms));
    }
    // Positives' outputs and targets, gathered level by level.
    let (mut reg, mut ctr, mut occ) = (Vec::new(), Vec::new(), Vec::new());
    let (mut loc, mut gmin, mut gmax, mut ctr_t, mut occ_t, mut unit) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut occ_mask = Vec::new();
    let mut located: Vec<([f64; 3], &GtBox, f64)> = Vec::new(); // (location, its box, level spacing)
    for (l, h) in heads.iter().enumerate() {
        let rows: Vec<(u32, usize)> = pos_rows.iter().filter(|p| p.0 == l).map(|p| (p.1, p.2)).collect();
        if rows.is_empty() {
            continue;
        }
        let idx = Tensor::from_vec(rows.iter().map(|r| r.0).collect::<Vec<_>>(), rows.len(), &device)?;
        reg.push(h.reg.index_select(&idx, 0)?);
        ctr.push(h.ctr.index_select(&idx, 0)?);
        occ.push(h.occ.index_select(&idx, 0)?);
        for (row, b) in rows {
            let p = location(h.coords[row as usize], h.stride, voxel_size);
            let bx = &boxes[b];
            loc.extend(p.map(|v| v as f32));
            gmin.extend((0..3).map(|k| (bx.center[k] - bx.size[k] / 2.0) as f32));
            gmax.extend((0..3).map(|k| (bx.center[k] + bx.size[k] / 2.0) as f32));
            unit.push(h.stride as f32 * voxel_size);
            // A box with no occlusion label (NaN: none given, nothing to estimate it from) adds
            // nothing to the occlusion term (trained only with --no-occlusion, see train).
            occ_t.push(if bx.occlusion.is_finite() { bx.occlusion as f32 } else { 0.0 });
            occ_mask.push(if bx.occlusion.is_finite() { 1.0f32 } else { 0.0 });
            located.push((p, bx, h.stride as f64 * voxel_size as f64));
        }
    }
    let reg = Tensor::cat(&reg, 0)?;
    for ((p, truth, spacing), r) in located.iter().zip(reg.to_vec2::<f32>()?) {
        ctr_t.push(quality_target(quality, *p, &r, *spacing, truth) as f32);
    }
    let ctr = Tensor::cat(&ctr, 0)?.squeeze(1)?;
    let occ = Tensor::cat(&occ, 0)?.squeeze(1)?;
    let t3 = |v: Vec<f32>| Tensor::from_vec(v, (n_pos, 3), &device);
    let unit = Tensor::from_vec(unit, (n_pos, 1), &device)?;
    let reg_loss = (diou_loss(&t3(loc)?, &reg, &unit, &t3(gmin)?, &t3(gmax)?)? / norm)?;
    let entropy = target_entropy(&ctr_t);
    let ctr_loss = ((bce_with_logits(&ctr, &Tensor::from_vec(ctr_t, n_pos, &device)?)? - entropy)? / norm)?;
    let occ_loss = ((candle_nn::ops::sigmoid(&occ)? - Tensor::from_vec(occ_t, n_pos, &device)?)?.abs()?.mul(&Tensor::from_vec(occ_mask, n_pos, &device)?)?.sum_all()? / norm)?;
    terms.reg = reg_loss.to_scalar::<f32>()? as f64;
    terms.ctr = ctr_loss.to_scalar::<f32>()? as f64;
    terms.occ = occ_loss.to_scalar::<f32>()? as f64;
    let mut total = ((cls + reg_loss)? + ctr_loss)?;
    if with_occlusion {
        total = (total + occ_loss)?;
    }
    Ok((total, terms))
}
