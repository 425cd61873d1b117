//! Detection metrics as the indoor 3D detection protocol FCAF3D reports: VOC-style average
//! precision over all scans (all-point interpolation) with axis-aligned 3D IoU, recall, and
//! the centre and diameter errors of matched detections. A detection matches only a fruit of
//! its own class; AP is averaged over the classes (mAP), the rest pooled over them.

use crate::geometry::boxes::{iou, Box3};

/// A detection as the metrics take it: its box, score, diameter (m) and class.
#[derive(Debug, Clone, PartialEq)]
pub struct Scored {
    pub bbox: Box3,
    pub score: f64,
    pub diameter: f64,
    pub class: usize,
}

/// A ground-truth fruit: its box, diameter (m), whether it is ignored, and its class. An
/// ignored box (VOC's "difficult": a fruit with too few points to be seen) counts neither as
/// a miss nor, when a detection matches it, as a false positive.
#[derive(Debug, Clone, PartialEq)]
pub struct Truth {
    pub bbox: Box3,
    pub diameter: f64,
    pub ignore: bool,
    pub class: usize,
}

/// One scan's detections and ground truth.
#[derive(Debug, Clone, Default)]
pub struct ScanResult {
    pub detections: Vec<Scored>,
    pub truth: Vec<Truth>,
}

/// One class's figures (a model with several classes; with one, the same as the whole).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ClassMetrics {
    pub class: usize,
    /// NaN (null in JSON) for a class with no ground truth: no recall to integrate over.
    pub ap: f64,
    pub ar: f64,
    pub true_positives: usize,
    pub ground_truth: usize,
    /// Its detections counted (those on a "difficult" fruit are not; a class with no truth
    /// has only false positives).
    pub detections: usize,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Metrics {
    pub iou_threshold: f64,
    /// The mean of the classes' APs over the classes with ground truth (mAP, as mmdet3d's
    /// indoor evaluation reports); with one class, the area under `curve`.
    pub ap: f64,
    /// Recall with every detection kept, over all classes.
    pub ar: f64,
    pub true_positives: usize,
    pub ground_truth: usize,
    /// Precision–recall points over all classes pooled, in score order.
    pub curve: Vec<(f64, f64)>,
    /// Mean centre and diameter errors (mm) of the matched detections.
    pub centre_error_mm: f64,
    pub diameter_error_mm: f64,
    /// Mean signed centre offset (detection − truth, mm) per axis: a systematic bias shows
    /// here, where the mean error alone cannot tell bias from scatter.
    pub centre_bias_mm: [f64; 3],
    /// The score threshold with the best F1 (keep detections scoring at least this), and its
    /// precision, recall and F1, all classes pooled: a data-driven `detect.score_threshold`.
    pub best_f1: [f64; 4],
    /// Each class seen in the detections or the truth, by index.
    pub per_class: Vec<ClassMetrics>,
}

/// A detection after matching: its score, class, whether it is a true positive, and for one
/// its centre offset (mm) and diameter error (mm).
struct Matched {
    score: f64,
    class: usize,
    true_positive: bool,
    offset_mm: [f64; 3],
    diameter_error_mm: f64,
}

/// Greedy matching per scan and class in score order, as VOC and mmdet3d's indoor evaluation
/// match: a detection goes to the truth box of its class it overlaps most; above the
/// threshold it is a true positive if that box is not yet matched, a false positive if it is
/// (a duplicate), ignored if the box is ignored (every detection of a "difficult" fruit). A
/// detection on a fruit of another class is a false positive, and that fruit stays a miss.
/// Then AP as the area under the precision envelope, per class.
pub fn evaluate(results: &[ScanResult], iou_threshold: f64) -> Metrics {
    let classes = results.iter().flat_map(|r| r.detections.iter().map(|d| d.class).chain(r.truth.iter().map(|t| t.class))).max().map_or(1, |m| m + 1);
    let mut all: Vec<Matched> = Vec::new();
    let mut n_gt = vec![0usize; classes];
    for r in results {
        for t in r.truth.iter().filter(|t| !t.ignore) {
            n_gt[t.class] += 1;
        }
        for class in 0..classes {
            let mut order: Vec<usize> = (0..r.detections.len()).filter(|i| r.detections[*i].class == class).collect();
            order.sort_by(|a, b| r.detections[*b].score.total_cmp(&r.detections[*a].score));
            let truth: Vec<usize> = (0..r.truth.len()).filter(|j| r.truth[*j].class == class).collect();
            let mut used = vec![false; r.truth.len()];
            for i in order {
                let d = &r.detections[i];
                // The first of equal overlaps, as VOC's argmax takes it.
                let best = truth.iter().map(|j| (*j, iou(&d.bbox, &r.truth[*j].bbox))).fold(None, |best: Option<(usize, f64)>, c| if best.is_some_and(|b| b.1.total_cmp(&c.1).is_ge()) { best } else { Some(c) });
                let miss = Matched { score: d.score, class, true_positive: false, offset_mm: [0.0; 3], diameter_error_mm: 0.0 };
                match best {
                    Some((j, v)) if v > iou_threshold && r.truth[j].ignore => {}
                    Some((j, v)) if v > iou_threshold && !used[j] => {
                        used[j] = true;
                        let (c, g) = (d.bbox.center(), r.truth[j].bbox.center());
                        all.push(Matched { true_positive: true, offset_mm: [0, 1, 2].map(|k| (c[k] - g[k]) * 1000.0), diameter_error_mm: (d.diameter - r.truth[j].diameter).abs() * 1000.0, ..miss });
                    }
                    _ => all.push(miss),
                }
            }
        }
    }
    all.sort_by(|a, b| b.score.total_cmp(&a.score));
    let per_class: Vec<ClassMetrics> = (0..classes)
        .filter(|c| n_gt[*c] > 0 || all.iter().any(|d| d.class == *c))
        .map(|class| {
            let mine: Vec<&Matched> = all.iter().filter(|d| d.class == class).collect();
            let curve = pr_curve(&mine, n_gt[class]);
            let tp = mine.iter().filter(|d| d.true_positive).count();
            let has_truth = n_gt[class] > 0;
            ClassMetrics {
                class,
                ap: if has_truth { average_precision(&curve) } else { f64::NAN },
                ar: if has_truth { tp as f64 / n_gt[class] as f64 } else { f64::NAN },
                true_positives: tp,
                ground_truth: n_gt[class],
                detections: mine.len(),
            }
        })
        .collect();
    let everything: Vec<&Matched> = all.iter().collect();
    let n_all: usize = n_gt.iter().sum();
    let curve = pr_curve(&everything, n_all);
    let tp = all.iter().filter(|d| d.true_positive).count();
    let mut best_f1 = [f64::NAN, 0.0, 0.0, 0.0];
    for (k, (r, p)) in curve.iter().enumerate() {
        let f1 = if r + p > 0.0 { 2.0 * r * p / (r + p) } else { 0.0 };
        // Ties in score form one threshold: only the last of a run counts.
        let run_ends = k + 1 == all.len() || all[k + 1].score < all[k].score;
        if run_ends && f1 > best_f1[3] {
            best_f1 = [all[k].score, *p, *r, f1];
        }
    }
    let matched: Vec<&Matched> = all.iter().filter(|d| d.true_positive).collect();
    let mean = |f: &dyn Fn(&Matched) -> f64| if matched.is_empty() { f64::NAN } else { matched.iter().map(|d| f(d)).sum::<f64>() / matched.len() as f64 };
    let with_truth: Vec<f64> = per_class.iter().filter(|c| c.ground_truth > 0).map(|c| c.ap).collect();
    Metrics {
        iou_threshold,
        // No truth at all: nothing to find, AP 0 as the curve's area (recall stays 0).
        ap: if with_truth.is_empty() { average_precision(&curve) } else { with_truth.iter().sum::<f64>() / with_truth.len() as f64 },
        ar: if n_all == 0 { 0.0 } else { tp as f64 / n_all as f64 },
        true_positives: tp,
        ground_truth: n_all,
        curve,
        centre_error_mm: mean(&|d| d.offset_mm.iter().map(|o| o * o).sum::<f64>().sqrt()),
        diameter_error_mm: mean(&|d| d.diameter_error_mm),
        best_f1,
        centre_bias_mm: [0, 1, 2].map(|k| mean(&|d| d.offset_mm[k])),
        per_class,
    }
}

/// Recall and precision after each detection, in score order, against `n_gt` fruits.
fn pr_curve(detections: &[&Matched], n_gt: usize) -> Vec<(f64, f64)> {
    let mut tp = 0usize;
    detections
        .iter()
        .enumerate()
        .map(|(k, d)| {
            tp += usize::from(d.true_positive);
            (if n_gt == 0 { 0.0 } else { tp as f64 / n_gt as f64 }, tp as f64 / (k + 1) as f64)
        })
        .collect()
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
