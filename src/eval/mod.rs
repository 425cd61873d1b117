//! Detection metrics as the indoor 3D detection protocol FCAF3D reports: VOC-style average
//! precision over all scans (all-point interpolation) with axis-aligned 3D IoU, recall, and
//! the centre and diameter errors of matched detections.

use crate::geometry::boxes::{iou, Box3};

/// One scan's detections (box, score, diameter) and ground truth (box, diameter, ignore).
/// An ignored truth box (VOC's "difficult": a fruit with too few points to be seen) counts
/// neither as a miss nor, when a detection matches it, as a false positive.
#[derive(Debug, Clone, Default)]
pub struct ScanResult {
    pub detections: Vec<(Box3, f64, f64)>,
    pub truth: Vec<(Box3, f64, bool)>,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Metrics {
    pub iou_threshold: f64,
    pub ap: f64,
    /// Recall with every detection kept.
    pub ar: f64,
    pub true_positives: usize,
    pub ground_truth: usize,
    /// Precision–recall points, in score order.
    pub curve: Vec<(f64, f64)>,
    /// Mean centre and diameter errors (mm) of the matched detections.
    pub centre_error_mm: f64,
    pub diameter_error_mm: f64,
    /// Mean signed centre offset (detection − truth, mm) per axis: a systematic bias shows
    /// here, where the mean error alone cannot tell bias from scatter.
    pub centre_bias_mm: [f64; 3],
    /// The score threshold with the best F1 (keep detections scoring at least this), and its
    /// precision, recall and F1: a data-driven `detect.score_threshold`.
    pub best_f1: [f64; 4],
}

/// Greedy matching per scan in score order, as VOC and mmdet3d's indoor evaluation match: a
/// detection goes to the truth box it overlaps most; above the threshold it is a true positive
/// if that box is not yet matched, a false positive if it is (a duplicate), ignored if the box
/// is ignored (every detection of a "difficult" fruit). Then AP as the area under the
/// precision envelope.
pub fn evaluate(results: &[ScanResult], iou_threshold: f64) -> Metrics {
    let mut all: Vec<(f64, bool, f64, f64)> = Vec::new(); // score, tp, centre err, diameter err
    let mut bias = [0.0f64; 3];
    let mut n_gt = 0;
    for r in results {
        n_gt += r.truth.iter().filter(|t| !t.2).count();
        let mut order: Vec<usize> = (0..r.detections.len()).collect();
        order.sort_by(|a, b| r.detections[*b].1.total_cmp(&r.detections[*a].1));
        let mut used = vec![false; r.truth.len()];
        for i in order {
            let (b, score, diam) = &r.detections[i];
            // The first of equal overlaps, as VOC's argmax takes it.
            let best = (0..r.truth.len()).map(|j| (j, iou(b, &r.truth[j].0))).fold(None, |best: Option<(usize, f64)>, c| if best.is_some_and(|b| b.1.total_cmp(&c.1).is_ge()) { best } else { Some(c) });
            match best {
                Some((j, v)) if v > iou_threshold && r.truth[j].2 => {}
                Some((j, v)) if v > iou_threshold && !used[j] => {
                    used[j] = true;
                    let (c, g) = (b.center(), r.truth[j].0.center());
                    let ce = (0..3).map(|k| (c[k] - g[k]).powi(2)).sum::<f64>().sqrt() * 1000.0;
                    for k in 0..3 {
                        bias[k] += (c[k] - g[k]) * 1000.0;
                    }
                    all.push((*score, true, ce, (diam - r.truth[j].1).abs() * 1000.0));
                }
                _ => all.push((*score, false, 0.0, 0.0)),
            }
        }
    }
    all.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut tp = 0usize;
    let mut curve = Vec::with_capacity(all.len());
    for (k, d) in all.iter().enumerate() {
        tp += usize::from(d.1);
        curve.push((if n_gt == 0 { 0.0 } else { tp as f64 / n_gt as f64 }, tp as f64 / (k + 1) as f64));
    }
    let ap = average_precision(&curve);
    let mut best_f1 = [f64::NAN, 0.0, 0.0, 0.0];
    for (k, (r, p)) in curve.iter().enumerate() {
        let f1 = if r + p > 0.0 { 2.0 * r * p / (r + p) } else { 0.0 };
        // Ties in score form one threshold: only the last of a run counts.
        let run_ends = k + 1 == all.len() || all[k + 1].0 < all[k].0;
        if run_ends && f1 > best_f1[3] {
            best_f1 = [all[k].0, *p, *r, f1];
        }
    }
    let matched: Vec<&(f64, bool, f64, f64)> = all.iter().filter(|d| d.1).collect();
    let mean = |f: &dyn Fn(&(f64, bool, f64, f64)) -> f64| if matched.is_empty() { f64::NAN } else { matched.iter().map(|d| f(d)).sum::<f64>() / matched.len() as f64 };
    Metrics {
        iou_threshold,
        ap,
        ar: if n_gt == 0 { 0.0 } else { tp as f64 / n_gt as f64 },
        true_positives: tp,
        ground_truth: n_gt,
        curve,
        centre_error_mm: mean(&|d| d.2),
        diameter_error_mm: mean(&|d| d.3),
        best_f1,
        centre_bias_mm: bias.map(|b| if matched.is_empty() { f64::NAN } else { b / matched.len() as f64 }),
    }
}

/// VOC all-point AP: precision made monotone from the right, integrated over recall.
pub fn average_precision(curve: &[(f64, f64)]) -> f64 {
    if curve.is_empty() {
        return 0.0;
    }
    let mut r = vec![0.0];
    let mut p = vec![0.0];
    for (rec, prec) in curve {
        r.push(*rec);
        p.push(*prec);
    }
    r.push(r[r.len() - 1]);
    p.push(0.0);
    for i in (0..p.len() - 1).rev() {
        p[i] = p[i].max(p[i + 1]);
    }
    (1..r.len()).map(|i| (r[i] - r[i - 1]) * p[i]).sum()
}
