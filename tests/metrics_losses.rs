//! Metrics and losses against hand-worked values; loss gradients against finite differences.

use candle_core::{Device, Tensor, Var};
use ff3d::eval::{average_precision, evaluate, ScanResult, Scored, Truth};
use ff3d::geometry::boxes::{diou, iou, nms, Box3};
use ff3d::infer::decode::{candidate, detect_shifted, fuse_passes, grid_shift_offsets, DetectParams, Detection};
use ff3d::train::data::GtBox;
use ff3d::train::loss::{bce_with_logits, diou_loss, focal_loss, quality_target, target_entropy, QualityTarget};

fn unit_box(x: f64) -> Box3 {
    Box3 { min: [x, 0.0, 0.0], max: [x + 1.0, 1.0, 1.0] }
}

/// A class-0 detection and truth box, as most tests take them.
fn scored(bbox: Box3, score: f64, diameter: f64) -> Scored {
    Scored { bbox, score, diameter, class: 0 }
}
fn truth_box(bbox: Box3, diameter: f64, ignore: bool) -> Truth {
    Truth { bbox, diameter, ignore, class: 0 }
}

#[test]
fn iou_diou_nms_by_hand() {
    let (a, b) = (unit_box(0.0), unit_box(0.5));
    assert!((iou(&a, &b) - 1.0 / 3.0).abs() < 1e-12);
    assert!((diou(&a, &b) - (1.0 / 3.0 - 0.25 / 4.25)).abs() < 1e-12);
    assert_eq!(iou(&a, &unit_box(2.0)), 0.0);
    assert_eq!(nms(&[a, b, unit_box(2.0)], &[0.9, 0.8, 0.7], 0.3), vec![0, 2]);
    assert_eq!(nms(&[a, b, unit_box(2.0)], &[0.9, 0.8, 0.7], 0.4), vec![0, 1, 2]);
}

#[test]
fn average_precision_and_recall_by_hand() {
    // Two fruits; detections in score order: hit, miss, hit.
    let r = ScanResult {
        detections: vec![scored(unit_box(0.0), 0.9, 1.0), scored(unit_box(5.0), 0.8, 1.0), scored(unit_box(10.05), 0.7, 1.1)],
        truth: vec![truth_box(unit_box(0.0), 1.0, false), truth_box(unit_box(10.0), 1.0, false)],
    };
    let m = evaluate(std::slice::from_ref(&r), 0.5);
    // Envelope: precision 1 up to recall 0.5, 2/3 up to recall 1.
    assert!((m.ap - (0.5 + 0.5 * 2.0 / 3.0)).abs() < 1e-12, "{}", m.ap);
    assert_eq!((m.ar, m.true_positives, m.ground_truth), (1.0, 2, 2));
    assert!((m.centre_error_mm - 25.0).abs() < 1e-9, "{}", m.centre_error_mm);
    assert!((m.diameter_error_mm - 50.0).abs() < 1e-9);
    // A duplicate of a matched fruit is a false positive; an ignored fruit is neither.
    let mut r2 = r.clone();
    r2.detections.push(scored(unit_box(0.0), 0.95, 1.0));
    r2.truth[1].ignore = true;
    let m2 = evaluate(&[r2], 0.5);
    assert_eq!((m2.ground_truth, m2.true_positives), (1, 1));
    // Scores 0.95 (hit), 0.9 (duplicate: FP), 0.8 (FP); the 0.7 one matches the ignored fruit.
    assert!((m2.ap - 1.0).abs() < 1e-12);
    assert_eq!(m2.curve.len(), 3);
    assert_eq!(average_precision(&[]), 0.0);
}

#[test]
fn a_duplicate_is_a_false_positive_even_beside_another_fruit_and_a_difficult_fruits_detections_are_ignored() {
    // VOC's and mmdet3d's rule: a detection goes to the truth it overlaps most. Fruits A and
    // B overlap (IoU 0.25); the second detection of A overlaps A by 0.82 and B by 0.33: a
    // duplicate of A (false positive), not a hit on B. Fruit C is difficult: both of its
    // detections are ignored, the second as much as the first.
    let r = ScanResult {
        detections: vec![scored(unit_box(0.0), 0.9, 1.0), scored(unit_box(0.1), 0.8, 1.0), scored(unit_box(20.0), 0.7, 1.0), scored(unit_box(20.05), 0.6, 1.0)],
        truth: vec![truth_box(unit_box(0.0), 1.0, false), truth_box(unit_box(0.6), 1.0, false), truth_box(unit_box(20.0), 1.0, true)],
    };
    let m = evaluate(std::slice::from_ref(&r), 0.25);
    assert_eq!((m.ground_truth, m.true_positives), (2, 1));
    assert_eq!(m.curve, vec![(0.5, 1.0), (0.5, 0.5)]);
    assert!((m.ap - 0.5).abs() < 1e-12, "{}", m.ap);
    // An overlap exactly at the threshold does not match (VOC's `>`).
    let at = ScanResult { detections: vec![scored(unit_box(0.6), 0.9, 1.0)], truth: vec![truth_box(unit_box(0.0), 1.0, false)] };
    let overlap = iou(&unit_box(0.6), &unit_box(0.0));
    assert_eq!(evaluate(std::slice::from_ref(&at), overlap).true_positives, 0);
    assert_eq!(evaluate(&[at], overlap - 1e-9).true_positives, 1);
}

#[test]
fn a_detection_counts_only_on_a_fruit_of_its_own_class_and_ap_is_the_mean_over_the_classes() {
    let (apple, pear, plum) = (0, 1, 2);
    let d = |x: f64, score: f64, class: usize| Scored { bbox: unit_box(x), score, diameter: 1.0, class };
    let t = |x: f64, class: usize| Truth { bbox: unit_box(x), diameter: 1.0, ignore: false, class };
    // A pear detection on an apple is no hit: the apple stays a miss, the detection a false
    // positive (a class-blind evaluation would count a true positive).
    let wrong = ScanResult { detections: vec![d(0.0, 0.9, pear)], truth: vec![t(0.0, apple)] };
    let m = evaluate(std::slice::from_ref(&wrong), 0.5);
    assert_eq!((m.true_positives, m.ground_truth, m.ap), (0, 1, 0.0), "{m:?}");
    assert_eq!(m.per_class.iter().map(|c| (c.class, c.true_positives, c.ground_truth, c.detections)).collect::<Vec<_>>(), vec![(apple, 0, 1, 0), (pear, 0, 0, 1)]);
    assert!(m.per_class[1].ap.is_nan(), "a class with no truth has no AP");
    // Apple: one hit (AP 1). Pear: a false positive on the apple at 0.8, then a hit at 0.7
    // (precision 1/2 at recall 1: AP 0.5). Plum: detected, never labelled, out of the mean.
    let two = ScanResult { detections: vec![d(0.0, 0.9, apple), d(0.0, 0.8, pear), d(10.0, 0.7, pear), d(20.0, 0.95, plum)], truth: vec![t(0.0, apple), t(10.0, pear)] };
    let m = evaluate(std::slice::from_ref(&two), 0.5);
    assert_eq!(m.per_class.iter().map(|c| c.ap).take(2).collect::<Vec<_>>(), vec![1.0, 0.5]);
    assert!((m.ap - 0.75).abs() < 1e-12, "{}", m.ap);
    assert_eq!((m.true_positives, m.ground_truth, m.ar), (2, 2, 1.0));
    // Pooled over the classes, in score order: plum FP, apple hit, pear FP, pear hit.
    assert_eq!(m.curve, vec![(0.0, 0.0), (0.5, 0.5), (0.5, 1.0 / 3.0), (1.0, 0.5)]);
    // Each class's figures are those of its detections and fruits evaluated alone.
    for class in [apple, pear] {
        let alone = ScanResult {
            detections: two.detections.iter().filter(|x| x.class == class).map(|x| Scored { class: 0, ..x.clone() }).collect(),
            truth: two.truth.iter().filter(|x| x.class == class).map(|x| Truth { class: 0, ..x.clone() }).collect(),
        };
        let a = evaluate(&[alone], 0.5);
        let c = &m.per_class[class];
        assert_eq!((a.ap, a.ar, a.true_positives, a.ground_truth), (c.ap, c.ar, c.true_positives, c.ground_truth), "class {class}");
        assert_eq!(a.per_class.len(), 1);
    }
}

#[test]
fn centerness_and_iou_targets_by_hand() {
    // An 8 cm cube at the origin; a location 2 cm off-centre in x on a 4 cm level.
    let truth = GtBox { center: [0.0; 3], size: [0.08; 3], class: 0, occlusion: 0.0, num_points: 100 };
    let loc = [0.02, 0.0, 0.0];
    // Face distances 0.06 / 0.02 in x, 0.04 / 0.04 elsewhere: centerness √(2/6).
    let any_reg = [0.0f32; 6];
    assert!((quality_target(QualityTarget::Centerness, loc, &any_reg, 0.04, &truth) - (1.0f64 / 3.0).sqrt()).abs() < 1e-12);
    // Predicted distances 4 cm on every face (reg 0 at unit 4 cm): the box is the truth
    // shifted 2 cm in x, IoU 6/10. The centerness target ignores the prediction; IoU does not.
    assert!((quality_target(QualityTarget::Iou, loc, &any_reg, 0.04, &truth) - 0.6).abs() < 1e-9);
    // Distances that reach the truth's faces exactly: IoU 1.
    let exact = [(0.06f32 / 0.04).ln(), (0.02f32 / 0.04).ln(), 0.0, 0.0, 0.0, 0.0];
    assert!((quality_target(QualityTarget::Iou, loc, &exact, 0.04, &truth) - 1.0).abs() < 1e-6);
    // A box half the size in y (2 cm each side) inside the truth: IoU 1/2.
    let thin = [(0.06f32 / 0.04).ln(), (0.02f32 / 0.04).ln(), 0.5f32.ln(), 0.5f32.ln(), 0.0, 0.0];
    assert!((quality_target(QualityTarget::Iou, loc, &thin, 0.04, &truth) - 0.5).abs() < 1e-6);
}

fn det(center: [f64; 3], edge: f64, score: f64) -> Detection {
    candidate(0, score, Box3::from_center_size(center, [edge; 3]), 0.5)
}

#[test]
fn grid_shift_passes_fuse_by_hand() {
    // Pass 0 sees two fruits, pass 1 the first one 2 cm further in x and nothing else.
    let passes = vec![vec![det([0.0; 3], 0.08, 0.6), det([1.0, 0.0, 0.0], 0.08, 0.4)], vec![det([0.02, 0.0, 0.0], 0.08, 0.2)]];
    let fused = fuse_passes(&passes, 0.25);
    assert_eq!(fused.len(), 2);
    // Score-weighted centre (0.6·0 + 0.2·0.02) / 0.8 = 5 mm; score (0.6 + 0.2) / 2.
    assert!((fused[0].center[0] - 0.005).abs() < 1e-12 && (fused[0].score - 0.4).abs() < 1e-12, "{:?}", fused[0]);
    assert!((fused[0].diameter - 0.08).abs() < 1e-12);
    // The fruit only one pass found keeps its box at half its score.
    assert!((fused[1].center[0] - 1.0).abs() < 1e-12 && (fused[1].score - 0.2).abs() < 1e-12);
    // Boxes overlapping by no more than the threshold stay apart (IoU of 8 cm cubes 4 cm apart: 1/3).
    assert_eq!(fuse_passes(&[vec![det([0.0; 3], 0.08, 0.6)], vec![det([0.04, 0.0, 0.0], 0.08, 0.5)]], 0.4).len(), 2);
    // detect_shifted undoes each pass's shift: a detector that finds a box at the first point
    // gives every pass's box at the unshifted point, so the fusion is that box at full score.
    let points = [[0.3f32, -0.2, 1.5]];
    for n in [1, 2, 4, 8] {
        let params = DetectParams { grid_shifts: n, ..Default::default() };
        let offsets = grid_shift_offsets(n, 0.02);
        assert_eq!(offsets.len(), n);
        let mut calls = 0;
        let out = detect_shifted(&points, 0.02, &params, |xyz| -> Result<Vec<Detection>, ()> {
            calls += 1;
            Ok(vec![det(xyz[0].map(|v| v as f64), 0.07, 0.9)])
        })
        .unwrap();
        assert_eq!((calls, out.len()), (n, 1));
        for k in 0..3 {
            assert!((out[0].center[k] - points[0][k] as f64).abs() < 1e-6, "{n} passes: {:?}", out[0]);
        }
        assert!((out[0].score - 0.9).abs() < 1e-12);
        // Each axis is shifted in half the passes (none with one pass).
        for k in 0..3 {
            assert_eq!(offsets.iter().filter(|o| o[k] > 0.0).count(), n / 2);
        }
    }
}

fn scalar(t: &Tensor) -> f64 {
    t.to_scalar::<f32>().unwrap() as f64
}

#[test]
fn losses_by_hand() {
    let d = Device::Cpu;
    let zero = Tensor::zeros((1, 1), candle_core::DType::F32, &d).unwrap();
    let one = Tensor::ones((1, 1), candle_core::DType::F32, &d).unwrap();
    assert!((scalar(&focal_loss(&zero, &one).unwrap()) - 0.25 * 0.25 * 2f64.ln()).abs() < 1e-6);
    assert!((scalar(&focal_loss(&zero, &zero).unwrap()) - 0.75 * 0.25 * 2f64.ln()).abs() < 1e-6);
    let t = Tensor::new(&[0.3f32], &d).unwrap();
    let x = Tensor::new(&[0.0f32], &d).unwrap();
    assert!((scalar(&bce_with_logits(&x, &t).unwrap()) - 2f64.ln()).abs() < 1e-6);
    // BCE − entropy is zero at the optimum logit ln(t / (1 − t)).
    let opt = Tensor::new(&[(0.3f32 / 0.7).ln()], &d).unwrap();
    assert!((scalar(&bce_with_logits(&opt, &t).unwrap()) - target_entropy(&[0.3])).abs() < 1e-6);
    // DIoU loss against the f64 box code on random boxes.
    use rand::{Rng, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(4);
    for _ in 0..50 {
        let loc: [f32; 3] = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(0.5..2.0)];
        let reg: Vec<f32> = (0..6).map(|_| rng.random_range(-1.0..0.5)).collect();
        let unit = 0.04f32;
        let gmin: Vec<f32> = (0..3).map(|k| loc[k] - rng.random_range(0.0..0.06)).collect();
        let gmax: Vec<f32> = (0..3).map(|k| gmin[k] + rng.random_range(0.02..0.09)).collect();
        let t3 = |v: &[f32]| Tensor::from_slice(v, (1, 3), &d).unwrap();
        let got = scalar(&diou_loss(&t3(&loc), &Tensor::from_slice(&reg, (1, 6), &d).unwrap(), &Tensor::new(&[[unit]], &d).unwrap(), &t3(&gmin), &t3(&gmax)).unwrap());
        let e = |i: usize| unit as f64 * (reg[i] as f64).exp();
        let pred = Box3 { min: [loc[0] as f64 - e(0), loc[1] as f64 - e(2), loc[2] as f64 - e(4)], max: [loc[0] as f64 + e(1), loc[1] as f64 + e(3), loc[2] as f64 + e(5)] };
        let gt = Box3 { min: [gmin[0] as f64, gmin[1] as f64, gmin[2] as f64], max: [gmax[0] as f64, gmax[1] as f64, gmax[2] as f64] };
        assert!((got - (1.0 - diou(&pred, &gt))).abs() < 1e-4, "{got} vs {}", 1.0 - diou(&pred, &gt));
    }
}

/// Central finite differences of `f` at `x` against candle's gradient.
fn check_gradient(f: &dyn Fn(&Tensor) -> Tensor, x0: &[f32], shape: (usize, usize)) {
    let d = Device::Cpu;
    let v = Var::from_tensor(&Tensor::from_slice(x0, shape, &d).unwrap()).unwrap();
    let grads = f(v.as_tensor()).backward().unwrap();
    let g: Vec<f32> = grads.get(v.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
    let h = 1e-2f32;
    for i in 0..x0.len() {
        let mut plus = x0.to_vec();
        let mut minus = x0.to_vec();
        plus[i] += h;
        minus[i] -= h;
        let fp = scalar(&f(&Tensor::from_slice(&plus, shape, &d).unwrap()));
        let fm = scalar(&f(&Tensor::from_slice(&minus, shape, &d).unwrap()));
        let fd = (fp - fm) / (2.0 * h as f64);
        assert!((fd - g[i] as f64).abs() < 2e-3 + 2e-2 * fd.abs(), "component {i}: finite difference {fd}, autograd {}", g[i]);
    }
}

#[test]
fn loss_gradients_match_finite_differences() {
    let d = Device::Cpu;
    let targets = Tensor::from_slice(&[1.0f32, 0.0, 0.0, 1.0], (4, 1), &d).unwrap();
    check_gradient(&|x| focal_loss(x, &targets).unwrap(), &[0.3, -1.2, 2.0, -0.4], (4, 1));
    let soft = Tensor::from_slice(&[0.2f32, 0.9, 0.5], (3, 1), &d).unwrap();
    check_gradient(&|x| bce_with_logits(x, &soft).unwrap(), &[0.1, 1.5, -0.7], (3, 1));
    let loc = Tensor::from_slice(&[0.0f32, 0.0, 1.0], (1, 3), &d).unwrap();
    let unit = Tensor::new(&[[0.04f32]], &d).unwrap();
    let gmin = Tensor::from_slice(&[-0.03f32, -0.05, 0.97], (1, 3), &d).unwrap();
    let gmax = Tensor::from_slice(&[0.05f32, 0.03, 1.05], (1, 3), &d).unwrap();
    check_gradient(&|r| diou_loss(&loc, r, &unit, &gmin, &gmax).unwrap(), &[0.1, -0.2, 0.3, 0.0, -0.1, 0.2], (1, 6));
}

#[test]
fn assignment_takes_one_level_by_fcaf3ds_rule_or_every_level() {
    use ff3d::train::assign::{assign, AssignParams};
    // One 8 cm box at the origin; a 2 cm level with 64 locations inside and a 4 cm level
    // with 8 (the cell centres at ±1, ±3 cm and ±2 cm), plus one outside on each.
    let grid = |step: f64, n: i32| -> Vec<[f64; 3]> {
        let v: Vec<f64> = (0..n).map(|i| (i as f64 - (n - 1) as f64 / 2.0) * step).collect();
        let mut out = vec![[0.2, 0.2, 0.2]];
        for x in &v {
            for y in &v {
                for z in &v {
                    out.push([*x, *y, *z]);
                }
            }
        }
        out
    };
    let levels = vec![grid(0.02, 4), grid(0.04, 2)];
    let b = GtBox { center: [0.0; 3], size: [0.08; 3], class: 0, occlusion: 0.0, num_points: 100 };
    let positives = |t: &ff3d::train::assign::LevelTargets| t.labels.iter().filter(|l| **l >= 0).count();
    // Both levels have at least 4 inside: FCAF3D's rule takes the coarsest, its 8 locations.
    let one = assign(&levels, std::slice::from_ref(&b), &AssignParams::default());
    assert_eq!((positives(&one[0]), positives(&one[1])), (0, 8));
    let every = assign(&levels, &[b], &AssignParams { every_level: true, ..Default::default() });
    assert_eq!((positives(&every[0]), positives(&every[1])), (8, 8));
    // On the 2 cm level the 8 most central locations: the cell centres at ±1 cm.
    for (i, l) in every[0].labels.iter().enumerate() {
        assert_eq!(*l >= 0, levels[0][i].iter().all(|v| (v.abs() - 0.01).abs() < 1e-9), "location {:?}", levels[0][i]);
    }
    assert_eq!(every[0].labels[0], -1, "outside the box");
}
