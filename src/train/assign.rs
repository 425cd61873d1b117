//! Location assignment: FCAF3D's multi-level rule with thresholds for small fruit.
//!
//! Per box, count the head locations strictly inside it on each level (finest first); take
//! the coarsest level before the first whose count falls below `min_points` (the finest if
//! even that one is below; the coarsest if none is). There, the `top_k` inside locations with
//! the highest centerness are positives. A location claimed by several boxes goes to the
//! smallest. FCAF3D uses 27 and 18, sized for furniture; a 6–9 cm apple covers only a
//! handful of 4 cm locations, hence 4 and 8 by default.
//!
//! With `every_level`, a box is assigned on every head level instead (its top-k inside
//! locations on each): a coarse level that prunes the finer one's voxels by its scores must
//! go on scoring the fruit the finer level detects.

use super::data::GtBox;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AssignParams {
    pub min_points: usize,
    pub top_k: usize,
    pub every_level: bool,
}

impl Default for AssignParams {
    fn default() -> Self {
        AssignParams { min_points: 4, top_k: 8, every_level: false }
    }
}

/// Targets of one level, per location.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LevelTargets {
    /// The class, or -1 for a negative.
    pub labels: Vec<i64>,
    /// The box (index into the scan's boxes) of each positive, -1 otherwise.
    pub boxes: Vec<i64>,
}

/// Face distances [x-, x+, y-, y+, z-, z+] of a location to a box.
pub fn face_distances(p: [f64; 3], b: &GtBox) -> [f64; 6] {
    let mut d = [0.0; 6];
    for k in 0..3 {
        d[2 * k] = p[k] - (b.center[k] - b.size[k] / 2.0);
        d[2 * k + 1] = (b.center[k] + b.size[k] / 2.0) - p[k];
    }
    d
}

/// √(Π min/max) over the axes; 0 outside the box.
pub fn centerness(d: &[f64; 6]) -> f64 {
    if d.iter().any(|v| *v <= 0.0) {
        return 0.0;
    }
    (0..3).map(|k| d[2 * k].min(d[2 * k + 1]) / d[2 * k].max(d[2 * k + 1])).product::<f64>().sqrt()
}

pub fn assign(levels: &[Vec<[f64; 3]>], boxes: &[GtBox], p: &AssignParams) -> Vec<LevelTargets> {
    let mut out: Vec<LevelTargets> = levels.iter().map(|l| LevelTargets { labels: vec![-1; l.len()], boxes: vec![-1; l.len()] }).collect();
    let volume = |b: &GtBox| b.size.iter().product::<f64>();
    for (bi, b) in boxes.iter().enumerate() {
        let inside: Vec<Vec<(usize, f64)>> = levels
            .iter()
            .map(|locs| {
                locs.iter()
                    .enumerate()
                    .filter_map(|(i, loc)| {
                        let c = centerness(&face_distances(*loc, b));
                        (c > 0.0).then_some((i, c))
                    })
                    .collect()
            })
            .collect();
        let mut level = levels.len() - 1;
        for (l, ins) in inside.iter().enumerate() {
            if ins.len() < p.min_points {
                level = l.saturating_sub(1);
                break;
            }
        }
        let chosen = if p.every_level { 0..levels.len() } else { level..level + 1 };
        for level in chosen {
            let mut cands = inside[level].clone();
            cands.sort_by(|a, b| b.1.total_cmp(&a.1));
            cands.truncate(p.top_k);
            for (i, _) in cands {
                let t = &mut out[level];
                let current = t.boxes[i];
                if current < 0 || volume(b) < volume(&boxes[current as usize]) {
                    t.boxes[i] = bi as i64;
                    t.labels[i] = b.class as i64;
                }
            }
        }
    }
    out
}
