//! Head outputs to detections: scores, boxes from the six face distances, occlusion, then
//! score threshold and axis-aligned 3D NMS.

use crate::geometry::boxes::{iou, nms, Box3};
use crate::sparse::Coord;

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Detection {
    pub class: usize,
    pub center: [f64; 3],
    pub size: [f64; 3],
    /// Fruit diameter: the mean box edge.
    pub diameter: f64,
    pub score: f64,
    /// Predicted occlusion ratio, 0..1.
    pub occlusion: f64,
    /// Centre and diameter come from the sphere fit to the Lidar rays (`refine.*`), not the
    /// network's box.
    pub refined: bool,
}

impl Detection {
    pub fn bbox(&self) -> Box3 {
        Box3::from_center_size(self.center, self.size)
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct DetectParams {
    pub score_threshold: f64,
    pub iou_threshold: f64,
    /// Candidates kept per level before NMS.
    pub pre_nms: usize,
    /// Passes over the scan, each shifted by a corner of a cube of half the finest head
    /// spacing (1: one pass; 2, 4 or 8), their detections fused (see `detect_shifted`).
    pub grid_shifts: usize,
}

impl DetectParams {
    /// What evaluation uses: every candidate down to 0.01 (FCAF3D's test `score_thr`), so
    /// AP integrates the whole precision–recall curve.
    pub fn for_evaluation() -> Self {
        DetectParams { score_threshold: 0.01, ..Default::default() }
    }
}

impl Default for DetectParams {
    /// The `detect.*` parameter defaults.
    fn default() -> Self {
        crate::params::Params::default().detect.to_detect()
    }
}

/// One level's raw outputs as plain arrays (any executor produces these).
pub struct LevelOutput<'a> {
    pub coords: &'a [Coord],
    pub stride: i32,
    pub cls: &'a [f32],
    pub classes: usize,
    pub ctr: &'a [f32],
    pub reg: &'a [f32],
    pub occ: &'a [f32],
}

pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// The location of a voxel at a tensor stride: the centre of its cell (m).
pub fn location(c: Coord, stride: i32, voxel_size: f32) -> [f64; 3] {
    let half = stride as f64 / 2.0;
    [(c[0] as f64 + half) * voxel_size as f64, (c[1] as f64 + half) * voxel_size as f64, (c[2] as f64 + half) * voxel_size as f64]
}

/// Face distances (m) [x-, x+, y-, y+, z-, z+] from log distances in units of the level's
/// location spacing `unit` (m): d = unit · exp(reg). Normalising by the spacing (as FCOS
/// does) starts a 4 cm level's boxes at ±4 cm, not FCAF3D's ±1 m, which no fruit box
/// overlaps, leaving DIoU without a gradient.
pub fn face_distances(reg: &[f32], unit: f64) -> [f64; 6] {
    std::array::from_fn(|k| unit * (reg[k] as f64).clamp(-20.0, 5.0).exp())
}

/// The box around `loc` (m) with face distances `d` (m).
pub fn box_from_face_distances(loc: [f64; 3], d: &[f64; 6]) -> Box3 {
    Box3 { min: [loc[0] - d[0], loc[1] - d[2], loc[2] - d[4]], max: [loc[0] + d[1], loc[1] + d[3], loc[2] + d[5]] }
}

/// A box from a location and log face distances (see `face_distances`).
pub fn box_from_distances(loc: [f64; 3], reg: &[f32], unit: f64) -> Box3 {
    box_from_face_distances(loc, &face_distances(reg, unit))
}

/// One candidate of class `class` from its score, box and occlusion probability.
pub fn candidate(class: usize, score: f64, b: Box3, occlusion: f64) -> Detection {
    let size = b.size();
    Detection { class, center: b.center(), size, diameter: (size[0] + size[1] + size[2]) / 3.0, score, occlusion, refined: false }
}

pub fn decode(levels: &[LevelOutput<'_>], voxel_size: f32, params: &DetectParams) -> Vec<Detection> {
    let per_level = levels
        .iter()
        .map(|l| {
            let unit = l.stride as f64 * voxel_size as f64;
            let mut level = Vec::new();
            for i in 0..l.coords.len() {
                let ctr = sigmoid(l.ctr[i]) as f64;
                for k in 0..l.classes {
                    let s = sigmoid(l.cls[i * l.classes + k]) as f64 * ctr;
                    if s > params.score_threshold {
                        let b = box_from_distances(location(l.coords[i], l.stride, voxel_size), &l.reg[i * 6..i * 6 + 6], unit);
                        level.push(candidate(k, s, b, sigmoid(l.occ[i]) as f64));
                    }
                }
            }
            level
        })
        .collect();
    finish(per_level, params)
}

/// Each level's candidates (over the score threshold, in site then class order) to
/// detections: the `pre_nms` best per level, then 3D NMS per class; best first. The GPU
/// executor decodes the candidates on the device and finishes here.
pub fn finish(per_level: Vec<Vec<Detection>>, params: &DetectParams) -> Vec<Detection> {
    let mut cands: Vec<Detection> = Vec::new();
    for mut level in per_level {
        // Stable: equal scores keep site order.
        level.sort_by(|a, b| b.score.total_cmp(&a.score));
        level.truncate(params.pre_nms);
        cands.extend(level);
    }
    let mut out = Vec::new();
    let classes = cands.iter().map(|d| d.class).max().map_or(0, |m| m + 1);
    for class in 0..classes {
        let idx: Vec<usize> = (0..cands.len()).filter(|i| cands[*i].class == class).collect();
        let boxes: Vec<Box3> = idx.iter().map(|i| cands[*i].bbox()).collect();
        let scores: Vec<f64> = idx.iter().map(|i| cands[*i].score).collect();
        for k in nms(&boxes, &scores, params.iou_threshold) {
            out.push(cands[idx[k]].clone());
        }
    }
    out.sort_by(|a, b| b.score.total_cmp(&a.score));
    out
}

/// Offsets (m) of `passes` grid shifts (1, 2, 4 or 8): the origin first, then corners of a
/// cube of edge `half_cell`, spread so that each axis is shifted in half the passes.
pub fn grid_shift_offsets(passes: usize, half_cell: f64) -> Vec<[f64; 3]> {
    let h = half_cell;
    match passes {
        0 | 1 => vec![[0.0; 3]],
        2 => vec![[0.0; 3], [h, h, h]],
        4 => vec![[0.0; 3], [h, h, 0.0], [h, 0.0, h], [0.0, h, h]],
        _ => (0..8).map(|i| [(i & 1) as f64 * h, ((i >> 1) & 1) as f64 * h, ((i >> 2) & 1) as f64 * h]).collect(),
    }
}

/// Test-time grid shifts: a head location sits at a fixed place in its cell, and its box
/// errors follow where the fruit falls in the cell. Detecting the scan again with the points
/// shifted by half a cell and averaging the boxes each fruit gets in the passes cancels part
/// of that. `params.grid_shifts` passes; `detect_once` detects one (shifted) cloud. With one
/// pass, its detections as they are.
pub fn detect_shifted<E>(xyz: &[[f32; 3]], half_cell: f64, params: &DetectParams, mut detect_once: impl FnMut(&[[f32; 3]]) -> Result<Vec<Detection>, E>) -> Result<Vec<Detection>, E> {
    let offsets = grid_shift_offsets(params.grid_shifts, half_cell);
    if offsets.len() == 1 {
        return detect_once(xyz);
    }
    let mut per_pass = Vec::with_capacity(offsets.len());
    for o in &offsets {
        let shifted: Vec<[f32; 3]> = xyz.iter().map(|p| [p[0] + o[0] as f32, p[1] + o[1] as f32, p[2] + o[2] as f32]).collect();
        let mut dets = detect_once(&shifted)?;
        for d in &mut dets {
            for k in 0..3 {
                d.center[k] -= o[k];
            }
        }
        per_pass.push(dets);
    }
    Ok(fuse_passes(&per_pass, params.iou_threshold))
}

/// Fuses the detections of several passes over one scan. Best first, each unclaimed
/// detection gathers the unclaimed ones of its class overlapping it by more than
/// `iou_threshold` (the NMS threshold: within a pass such boxes are duplicates); the fused box
/// and occlusion are their score-weighted means, and the score is the mean over the passes of
/// each pass's best member (0 for a pass that missed the fruit), so a box only one pass found
/// ranks below one every pass found.
pub fn fuse_passes(per_pass: &[Vec<Detection>], iou_threshold: f64) -> Vec<Detection> {
    let mut all: Vec<(usize, &Detection)> = per_pass.iter().enumerate().flat_map(|(p, ds)| ds.iter().map(move |d| (p, d))).collect();
    all.sort_by(|a, b| b.1.score.total_cmp(&a.1.score));
    let boxes: Vec<Box3> = all.iter().map(|(_, d)| d.bbox()).collect();
    let mut claimed = vec![false; all.len()];
    let mut out = Vec::new();
    for i in 0..all.len() {
        if claimed[i] {
            continue;
        }
        let (mut lo, mut hi, mut occ, mut weight) = ([0.0; 3], [0.0; 3], 0.0, 0.0);
        let mut best = vec![0.0f64; per_pass.len()];
        for j in i..all.len() {
            let (pass, d) = all[j];
            if claimed[j] || d.class != all[i].1.class || (j != i && iou(&boxes[i], &boxes[j]) <= iou_threshold) {
                continue;
            }
            claimed[j] = true;
            let w = d.score.max(1e-12);
            for k in 0..3 {
                lo[k] += w * boxes[j].min[k];
                hi[k] += w * boxes[j].max[k];
            }
            occ += w * d.occlusion;
            weight += w;
            best[pass] = best[pass].max(d.score);
        }
        let fused = Box3 { min: lo.map(|v| v / weight), max: hi.map(|v| v / weight) };
        out.push(candidate(all[i].1.class, best.iter().sum::<f64>() / per_pass.len() as f64, fused, occ / weight));
    }
    out.sort_by(|a, b| b.score.total_cmp(&a.score));
    out
}
