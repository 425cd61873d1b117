//! Sphere refinement against exact geometry: synthetic scans ray-cast here onto a known sphere
//! (with the Lidar's range noise, a leaf in front and a background behind), and the
//! simulator's closed-loop trials scored against its exact apples.

use ff3d::infer::refine::{fill_uncoloured, FILL_MIN_AGREEMENT, edge_shift, fit_sphere, fit_sphere_views, reach, refine_detections, Neighbour, RefineParams, ReturnColour, ViewRays};
use ff3d::infer::Detection;
use ff3d::mapping::{to_base, FruitMap, MapParams};
use nalgebra::{Isometry3, Vector3};
use rand::{Rng, SeedableRng};

fn params() -> RefineParams {
    ff3d::params::Params::default().refine.to_refine()
}

/// First hit of the ray `origin + t dir` with a sphere, if any.
fn hit_sphere(origin: Vector3<f64>, dir: Vector3<f64>, centre: Vector3<f64>, r: f64) -> Option<f64> {
    let q = centre - origin;
    let along = dir.dot(&q);
    let disc = r * r - (q.norm_squared() - along * along);
    (disc >= 0.0 && along > 0.0).then(|| along - disc.sqrt())
}

fn normal(rng: &mut impl Rng) -> f64 {
    let (u1, u2): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random());
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A scan from `origin` of an apple (`centre`, `r`) before a background wall at z = 1.2 m,
/// with `leaf` (an occluding disc: centre, radius) in front when given. Rays on a regular
/// angular grid about the apple's direction; ranges with `sigma` Gaussian noise. Returns
/// points and what their colour says (apple: fruit; leaf, wall: other).
fn synthetic_scan(origin: Vector3<f64>, centre: Vector3<f64>, r: f64, leaf: Option<(Vector3<f64>, f64)>, sigma: f64, seed: u64) -> (Vec<[f32; 3]>, Vec<ReturnColour>) {
    synthetic_scan_of(origin, &[(centre, r)], leaf, sigma, seed)
}

/// [`synthetic_scan`] of several apples (centre, radius), the grid about the first.
fn synthetic_scan_of(origin: Vector3<f64>, apples: &[(Vector3<f64>, f64)], leaf: Option<(Vector3<f64>, f64)>, sigma: f64, seed: u64) -> (Vec<[f32; 3]>, Vec<ReturnColour>) {
    let discs: Vec<_> = leaf.into_iter().map(|(c, r)| (c, r, ReturnColour::Other)).collect();
    synthetic_scan_with(origin, apples, &discs, sigma, seed)
}

/// [`synthetic_scan_of`] with any number of flat discs facing the sensor (centre, radius, and
/// what their returns' colour says: a leaf the camera sees is `Other`, one it cannot see
/// `Unknown`).
fn synthetic_scan_with(origin: Vector3<f64>, apples: &[(Vector3<f64>, f64)], discs: &[(Vector3<f64>, f64, ReturnColour)], sigma: f64, seed: u64) -> (Vec<[f32; 3]>, Vec<ReturnColour>) {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let axis = (apples[0].0 - origin).normalize();
    let u = axis.cross(&Vector3::y()).normalize();
    let v = axis.cross(&u);
    let (mut xyz, mut colour) = (Vec::new(), Vec::new());
    let n = 90;
    for i in 0..n {
        for j in 0..n {
            // ±0.12 rad around the apple: its disc and a wide ring of background.
            let (a, b) = (-0.12 + 0.24 * i as f64 / (n - 1) as f64, -0.12 + 0.24 * j as f64 / (n - 1) as f64);
            let dir = (axis + u * a + v * b).normalize();
            let wall = (1.2 - origin.z) / dir.z;
            let mut best = (wall, ReturnColour::Other);
            for (centre, r) in apples {
                if let Some(t) = hit_sphere(origin, dir, *centre, *r).filter(|t| *t < best.0) {
                    best = (t, ReturnColour::Fruit);
                }
            }
            for (dc, dr, dcolour) in discs {
                let t = (dc - origin).dot(&axis) / dir.dot(&axis);
                if t < best.0 && (origin + dir * t - dc).norm() < *dr {
                    best = (t, *dcolour);
                }
            }
            let p = origin + dir * (best.0 + sigma * normal(&mut rng));
            xyz.push([p.x as f32, p.y as f32, p.z as f32]);
            colour.push(best.1);
        }
    }
    (xyz, colour)
}

fn detection(centre: Vector3<f64>, diameter: f64) -> Detection {
    Detection { class: 0, center: centre.into(), size: [diameter; 3], diameter, score: 0.8, occlusion: 0.1, refined: false }
}

/// A whole apple seen in one scan is fitted to within a millimetre and a half on average from
/// a detection a centimetre off. The centre's error is almost all along the view: the depth
/// the range noise (2 cm, a few hundred returns) leaves, about a millimetre rms.
#[test]
fn a_whole_apple_is_fitted_within_two_millimetres_from_a_centimetre_off_detection() {
    let p = params();
    let (centre, r) = (Vector3::new(0.02, -0.01, 0.6), 0.037);
    let origin = Vector3::new(0.07, -0.02, 0.0);
    let seeds = 8;
    let mut centre_sum = 0.0;
    for seed in 0..seeds {
        let (xyz, colour) = synthetic_scan(origin, centre, r, None, p.range_noise_m, seed);
        // The detector's typical miss: 1 cm off the centre, 8 mm off the diameter.
        let off = Vector3::new(0.006, -0.005, 0.0065);
        let d = detection(centre + off, 2.0 * r + 0.008);
        let fit = fit_sphere(&d, &xyz, &colour, origin.into(), &p).expect("rays near the detection");
        let centre_err = (Vector3::from(fit.centre) - centre).norm();
        let diameter_err = (fit.diameter - 2.0 * r).abs();
        centre_sum += centre_err;
        assert!(centre_err < 0.0025, "seed {seed}: centre off by {:.2} mm", centre_err * 1e3);
        assert!(diameter_err < 0.001, "seed {seed}: diameter off by {:.2} mm", diameter_err * 1e3);
        assert!(fit.accepted(&p), "seed {seed}: a whole apple is trusted ({:?})", fit.visible);
        assert!(fit.best_visible() > 0.9, "{:?}", fit.visible);
    }
    let mean = centre_sum / seeds as f64;
    assert!(mean < 0.0015, "mean centre error {:.2} mm", mean * 1e3);
}

/// The fit is a continuous function of its start: detections a micrometre apart (the last
/// bits a GPU or another CPU's matrix kernels change) give fits micrometres apart, not tens
/// of micrometres, so the CPU and GPU executors' refined detections agree.
#[test]
fn detections_a_micrometre_apart_give_the_same_fit() {
    let p = params();
    let (centre, r) = (Vector3::new(0.02, -0.01, 0.6), 0.037);
    let origin = Vector3::new(0.07, -0.02, 0.0);
    // A whole apple, and one half behind a leaf (the fits most sensitive to their start).
    for (seed, leaf) in [(0, None), (1, Some((Vector3::new(0.035, -0.01, 0.52), 0.03)))] {
        let (xyz, colour) = synthetic_scan(origin, centre, r, leaf, p.range_noise_m, seed);
        let start = centre + Vector3::new(0.006, -0.005, 0.0065);
        let fit = |nudge: Vector3<f64>| fit_sphere(&detection(start + nudge, 2.0 * r + 0.008), &xyz, &colour, origin.into(), &p).expect("rays near the detection");
        let a = fit(Vector3::zeros());
        for nudge in [Vector3::new(1e-6, 0.0, 0.0), Vector3::new(0.0, -1e-6, 1e-6)] {
            let b = fit(nudge);
            let moved = (Vector3::from(a.centre) - Vector3::from(b.centre)).norm().max((a.diameter - b.diameter).abs());
            assert!(moved < 2e-5, "seed {seed}: a start {:.1} µm away moved the fit by {:.1} µm", nudge.norm() * 1e6, moved * 1e6);
        }
    }
}

#[test]
fn refine_detections_replaces_the_box_and_counts_what_it_did() {
    let p = params();
    let (centre, r) = (Vector3::new(-0.03, 0.02, 0.55), 0.04);
    let origin = Vector3::zeros();
    let (xyz, colour) = synthetic_scan(origin, centre, r, None, p.range_noise_m, 11);
    // One detection on the apple, one in empty space beside it (no returns of its own).
    let mut dets = vec![detection(centre + Vector3::new(0.008, 0.0, -0.006), 0.072), detection(Vector3::new(0.5, 0.5, 0.55), 0.07)];
    let before = dets[1].clone();
    let stats = refine_detections(&mut dets, &xyz, &colour, origin.into(), &p);
    assert_eq!((stats.refined, stats.kept), (1, 1), "{stats:?}");
    assert!(dets[0].refined && !dets[1].refined);
    assert_eq!(dets[1], before, "an unsupported detection stays as the network gave it");
    assert!((Vector3::from(dets[0].center) - centre).norm() < 0.002);
    assert_eq!(dets[0].size, [dets[0].diameter; 3]);
}

#[test]
fn a_mostly_hidden_apple_keeps_the_detectors_estimate() {
    let p = params();
    let (centre, r) = (Vector3::new(0.0, 0.0, 0.6), 0.037);
    let origin = Vector3::zeros();
    // A leaf 4 cm in front covers the whole apple but a rim.
    let leaf = (Vector3::new(0.0, 0.0, 0.52), 0.036);
    let (xyz, colour) = synthetic_scan(origin, centre, r, Some(leaf), p.range_noise_m, 5);
    let mut dets = vec![detection(centre + Vector3::new(0.01, 0.0, 0.0), 0.08)];
    let before = dets.clone();
    let stats = refine_detections(&mut dets, &xyz, &colour, origin.into(), &p);
    assert_eq!(stats.kept, 1, "{stats:?}");
    assert_eq!(dets, before);
}

/// A second apple hiding part of the fitted one: its returns are fruit-coloured too and lie
/// in front of the fitted sphere, so a fit that has to explain them alone shrinks and slides
/// away from them. Given as a neighbour, it explains its own rays and hides the sphere
/// there, also when it hangs 16 cm nearer the sensor, far from the fitted apple in space
/// but over a quarter of its disc as the sensor sees it (a plain-view apple in the trials
/// shrank by 23 mm behind one such: only fruits near it in space were its neighbours). An
/// apple touching it beside it does no harm either way.
#[test]
fn a_neighbouring_apple_explains_its_own_returns_in_the_fit() {
    let p = params();
    let origin = Vector3::zeros();
    let (centre, r) = (Vector3::new(0.0, 0.0, 0.6), 0.037);
    let in_front = (Vector3::new(0.045, 0.0, 0.54), 0.033);
    let far_in_front = (Vector3::new(0.05, 0.0, 0.45), 0.035);
    let beside = (Vector3::new(0.075, 0.004, 0.61), 0.036);
    let cases = [
        ("in front", in_front, Vector3::new(-0.006, 0.004, 0.006)),
        ("far in front", far_in_front, Vector3::new(-0.004, -0.005, 0.006)),
        ("beside", beside, Vector3::new(0.008, 0.0, 0.004)),
    ];
    for (name, other, off) in cases {
        let (mut err_alone, mut err_with) = (0.0, 0.0);
        for seed in 0..3 {
            let (xyz, colour) = synthetic_scan_of(origin, &[(centre, r), other], None, p.range_noise_m, 40 + seed);
            let prior = centre + off;
            let view = ViewRays::select(&xyz, &colour, origin, prior, reach(0.075), p.range_noise_m);
            let neighbours = Neighbour::near([(other.0.into(), 2.0 * other.1)], usize::MAX, prior, reach(0.075), &[origin]);
            assert_eq!(neighbours.len(), 1, "{name}: the other apple covers rays the fit looks at");
            let near_in_space = Neighbour::near([(other.0.into(), 2.0 * other.1)], usize::MAX, prior, reach(0.075), &[]);
            assert_eq!(near_in_space.len(), usize::from(name != "far in front"), "{name}: within reach in space");
            let alone = fit_sphere_views(std::slice::from_ref(&view), prior, 0.075, &[], &p).unwrap();
            let with = fit_sphere_views(&[view], prior, 0.075, &neighbours, &p).unwrap();
            let errors = |f: &ff3d::infer::refine::SphereFit| ((Vector3::from(f.centre) - centre).norm(), (f.diameter - 2.0 * r).abs());
            let (c, d) = errors(&with);
            assert!(c < 0.002 && d < 0.002, "{name}, seed {seed}: off by {:.1} mm (centre), {:.1} mm (diameter)", c * 1e3, d * 1e3);
            err_with += c + d;
            err_alone += errors(&alone).0 + errors(&alone).1;
        }
        let (with, alone) = (err_with / 3.0 * 1e3, err_alone / 3.0 * 1e3);
        match name {
            "in front" | "far in front" => assert!(with < 0.5 * alone, "{name}: centre + diameter error {with:.1} mm with the neighbour, {alone:.1} mm alone"),
            _ => assert!(with < alone + 0.5, "{name}: centre + diameter error {with:.1} mm with the neighbour, {alone:.1} mm alone"),
        }
    }
}

#[test]
fn bad_input_is_refused_without_a_panic() {
    let p = params();
    let origin = [0.0; 3];
    let (xyz, colour) = synthetic_scan(Vector3::zeros(), Vector3::new(0.0, 0.0, 0.6), 0.037, None, p.range_noise_m, 2);
    // Non-finite and degenerate detections, non-finite returns, and no returns at all.
    let mut dets = vec![detection(Vector3::new(f64::NAN, 0.0, 0.6), 0.07), detection(Vector3::new(0.0, 0.0, 0.6), 0.0), detection(Vector3::new(0.0, 0.0, 0.6), f64::INFINITY)];
    let stats = refine_detections(&mut dets, &xyz, &colour, origin, &p);
    assert_eq!(stats.kept, 3, "{stats:?}");
    let mut nan_xyz = xyz.clone();
    for p in nan_xyz.iter_mut().step_by(3) {
        *p = [f32::NAN, 0.0, f32::INFINITY];
    }
    let mut one = vec![detection(Vector3::new(0.005, 0.0, 0.605), 0.08)];
    refine_detections(&mut one, &nan_xyz, &colour, origin, &p);
    assert!(one[0].center.iter().all(|v| v.is_finite()) && one[0].diameter.is_finite());
    let mut none = vec![detection(Vector3::new(0.0, 0.0, 0.6), 0.07)];
    assert_eq!(refine_detections(&mut none, &[], &[], origin, &p).kept, 1);
}

#[test]
fn scans_from_one_pose_merge_into_one_view_with_the_same_returns() {
    let p = params();
    let (centre, r) = (Vector3::new(0.02, -0.01, 0.5), 0.036);
    let prior = centre + Vector3::new(0.006, -0.005, 0.007);
    let select = |origin: Vector3<f64>, seed: u64| {
        let (xyz, colour) = synthetic_scan(origin, centre, r, None, p.range_noise_m, seed);
        ViewRays::select(&xyz, &colour, origin, prior, reach(0.07), p.range_noise_m)
    };
    for shift in [0.0, 0.0015] {
        let (a, b) = (select(Vector3::zeros(), 31), select(Vector3::new(shift, 0.0, 0.0), 32));
        assert!(a.same_pose(&b));
        let separate = fit_sphere_views(&[a.clone(), b.clone()], prior, 0.07, &[], &p).unwrap();
        let mut merged = a.clone();
        merged.merge(b.clone());
        assert_eq!(merged.len(), a.len() + b.len());
        let one = fit_sphere_views(&[merged], prior, 0.07, &[], &p).unwrap();
        assert_eq!(one.visible.len(), 1);
        // The same returns: from the same origin the same fit. 1.5 mm apart, the rays'
        // directions from the one origin differ a little from the Lidar's (0.4 mm here).
        let tol = if shift == 0.0 { 1e-5 } else { 5e-4 };
        let gap = (Vector3::from(one.centre) - Vector3::from(separate.centre)).norm();
        assert!(gap < tol && (one.diameter - separate.diameter).abs() < tol, "shift {shift}: {:.3} mm apart", gap * 1e3);
        assert!((Vector3::from(one.centre) - centre).norm() < 0.002);
    }
    assert!(!select(Vector3::zeros(), 1).same_pose(&select(Vector3::new(0.0, 0.005, 0.0), 2)), "5 mm apart is another view");
}

#[test]
fn the_map_fits_each_fruit_to_every_view_that_detected_it() {
    let p = params();
    let (centre, r) = (Vector3::new(0.8, 0.1, 0.4), 0.036);
    let mut map = FruitMap::new(MapParams::default());
    // Two views from either side; each sees the apple with a leaf over part of its rim.
    for (k, eye) in [Vector3::new(0.3, -0.1, 0.4), Vector3::new(0.35, 0.35, 0.45)].into_iter().enumerate() {
        let t_base_camera = Isometry3::face_towards(&eye.into(), &centre.into(), &Vector3::z());
        let inv = t_base_camera.inverse();
        let c_cam = inv * nalgebra::Point3::from(centre);
        // Scan in the camera frame (sensor at its origin), then the map gets it in base.
        let leaf_cam = c_cam.coords + Vector3::new(0.03, 0.0, -0.06);
        let (xyz_cam, colour) = synthetic_scan(Vector3::zeros(), c_cam.coords, r, Some((leaf_cam, 0.012)), p.range_noise_m, 20 + k as u64);
        let d = detection(c_cam.coords + Vector3::new(-0.007, 0.006, 0.008), 2.0 * r - 0.009);
        map.update(&[to_base(&d, &t_base_camera)], k as u64);
        let xyz_base: Vec<[f32; 3]> = xyz_cam
            .iter()
            .map(|q| {
                let b = t_base_camera * nalgebra::Point3::new(q[0] as f64, q[1] as f64, q[2] as f64);
                [b.x as f32, b.y as f32, b.z as f32]
            })
            .collect();
        let o = t_base_camera.translation.vector;
        let stats = map.refine(&xyz_base, &colour, [o.x, o.y, o.z], k as u64, &p);
        assert_eq!(stats.refined + stats.kept, 1);
    }
    assert_eq!(map.len(), 1, "one apple seen twice stays one fruit");
    let f = &map.fruits[0];
    assert_eq!(f.observations, 2);
    assert!(f.sphere_fit, "the views fix the sphere");
    let (centre_err, diameter_err) = ((Vector3::from(f.center) - centre).norm(), (f.diameter - 2.0 * r).abs());
    assert!(centre_err < 0.003 && diameter_err < 0.003, "centre {:.2} mm, diameter {:.2} mm off", centre_err * 1e3, diameter_err * 1e3);
    // The detections' own estimate is kept beside the fit (it is the fit's prior).
    assert!((Vector3::from(f.detected_center) - centre).norm() > 0.005);
}

/// A candidate (a map fruit fewer than `map.min_observations` scans detected) is no fit's
/// neighbour. Here one false detection, in the first of three scans from one pose, puts a
/// fruit 12 cm in front of a real apple, over most of its disc as the sensor sees it; the
/// apple's returns there lie far behind it. As a neighbour it takes those rays from the
/// apple's fit (8 mm off in centre and 7 mm in diameter here; a false entry like it turned a
/// 1.9 mm fit into a 12.3 mm one in the trials); as a candidate it is left out, and the fit is
/// the one with no false detection at all.
#[test]
fn a_candidate_in_front_is_not_a_neighbour_of_the_fit() {
    let p = params();
    let (centre, r) = (Vector3::new(0.0, 0.0, 0.6), 0.037);
    let origin = Vector3::zeros();
    let ghost = detection(Vector3::new(0.01, 0.0, 0.48), 0.07);
    let fit_with = |min_observations: u32, with_ghost: bool| {
        let mut map = FruitMap::new(MapParams { min_observations, ..MapParams::default() });
        for k in 0..3u64 {
            let (xyz, colour) = synthetic_scan(origin, centre, r, None, p.range_noise_m, 60 + k);
            let mut detections = vec![to_base(&detection(centre + Vector3::new(-0.006, 0.005, 0.007), 0.078), &Isometry3::identity())];
            if with_ghost && k == 0 {
                detections.push(to_base(&ghost, &Isometry3::identity()));
            }
            map.update(&detections, k as u64);
            map.refine(&xyz, &colour, origin.into(), k as u64, &p);
        }
        let apple = map.fruits.iter().find(|f| (Vector3::from(f.detected_center) - centre).norm() < 0.02).expect("the apple is mapped").clone();
        assert!(apple.sphere_fit, "the apple is fitted (min_observations {min_observations}, ghost {with_ghost})");
        ((Vector3::from(apple.center) - centre).norm() * 1e3, (apple.diameter - 2.0 * r).abs() * 1e3)
    };
    let clean = fit_with(3, false);
    let candidate = fit_with(3, true);
    let confirmed = fit_with(1, true);
    let report = format!("centre, diameter error (mm): no ghost {clean:.2?}, ghost a candidate {candidate:.2?}, ghost confirmed {confirmed:.2?}");
    eprintln!("{report}");
    assert_eq!(candidate, clean, "{report}");
    assert!(clean.0 < 2.0 && clean.1 < 2.0, "{report}");
    assert!(confirmed.0 + confirmed.1 > 2.0 * (clean.0 + clean.1) + 1.0, "the confirmed ghost, a neighbour, hides most of the apple: {report}");
}

#[test]
fn refinement_lowers_the_oracles_map_error_in_closed_loop_trials() {
    use ff3d::trial::{run_trial, Detector, Planner};
    let config = ff3d::sim::scenario::SimConfig::default();
    let mut on = ff3d::params::Params::default();
    on.refine.enabled = true;
    let mut off = on.clone();
    off.refine.enabled = false;
    let (mut err_on, mut err_off) = (0.0, 0.0);
    for (k, seed) in [7100u64, 7101].into_iter().enumerate() {
        let a = run_trial(k, seed, &config, Planner::Sweep, 3, 1, &Detector::Oracle, &on).unwrap();
        let b = run_trial(k, seed, &config, Planner::Sweep, 3, 1, &Detector::Oracle, &off).unwrap();
        assert_eq!(a.score.found, b.score.found, "seed {seed}: refinement neither loses nor invents apples");
        err_on += a.score.centre_error_mm;
        err_off += b.score.centre_error_mm;
    }
    assert!(err_on < err_off, "mean centre error with refinement {:.1} mm, without {:.1} mm", err_on / 2.0, err_off / 2.0);
}

/// The fruit-colour test against the simulator's truth of what each Lidar return hit, for
/// the coloured returns within 4 cm of an apple's surface (the ones a fit looks at): apples
/// pass, and bark, stems and leaves mostly do not. Bark and stems lean red, so the red ratio
/// alone passes them; the saturation test is what rejects them.
#[test]
fn the_fruit_colour_test_passes_apples_and_rejects_bark_near_them() {
    use ff3d::infer::refine::may_be_fruit;
    use ff3d::sim::world::Kind;
    let sim = ff3d::params::Params::default();
    let with = params();
    let without = RefineParams { min_saturation: 0.0, ..params() };
    // (returns, passed with the saturation test, passed without) per kind.
    let mut counts: std::collections::BTreeMap<&str, [usize; 3]> = Default::default();
    for seed in [7100u64, 7101] {
        let session = ff3d::sim::scenario::Session::new(&ff3d::sim::scenario::SimConfig::default(), seed).unwrap();
        for pose in session.scan_path(2) {
            let joints = session.reach(&pose, &ff3d::nbv::ur5::HOME).expect("the scan path is reachable");
            let view = session.simulate_view(0, joints).unwrap();
            let (colored, _) = ff3d::sim::output::colorize_view(&session, &view, &sim);
            let t_base_lidar = view.t_base_camera * session.t_camera_lidar_published;
            for (i, rgb) in colored.source_index.iter().zip(&colored.rgb) {
                let p = view.lidar.points[*i as usize];
                let p = t_base_lidar * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                if !session.scene.apples.iter().any(|a| (a.centre - p).norm() < a.radius + 0.04) {
                    continue;
                }
                let kind = match view.lidar.primitive[*i as usize].map(|k| session.scene.world.primitives[k as usize].kind) {
                    Some(Kind::Apple(_)) => "apple",
                    Some(Kind::Bark) | Some(Kind::Stem) => "bark and stems",
                    Some(Kind::Leaf { .. }) => "leaves",
                    _ => "other",
                };
                let c = counts.entry(kind).or_default();
                c[0] += 1;
                c[1] += may_be_fruit(*rgb, &with) as usize;
                c[2] += may_be_fruit(*rgb, &without) as usize;
            }
        }
    }
    let share = |kind: &str, k: usize| {
        let c = counts[kind];
        assert!(c[0] > 200, "{kind}: only {} returns near the apples", c[0]);
        c[k] as f64 / c[0] as f64
    };
    eprintln!("passed with / without the saturation test: apples {:.3} / {:.3}, bark and stems {:.3} / {:.3}, leaves {:.3} / {:.3}", share("apple", 1), share("apple", 2), share("bark and stems", 1), share("bark and stems", 2), share("leaves", 1), share("leaves", 2));
    // Measured 0.916 (0.922 without the saturation test) with today's rosette and 0.930 (0.938)
    // with the one before session 53: the apple returns that fail, fail on the colour they took,
    // with or without this test (which the next line bounds).
    assert!(share("apple", 1) > 0.9, "apples passed: {:.3} ({counts:?})", share("apple", 1));
    assert!(share("apple", 2) - share("apple", 1) < 0.02, "the saturation test rejects apples ({counts:?})");
    assert!(share("bark and stems", 2) > 0.5, "bark passes the red ratio alone ({counts:?})");
    assert!(share("bark and stems", 1) < 0.15, "bark and stems passed: {:.3} ({counts:?})", share("bark and stems", 1));
    assert!(share("leaves", 1) < 0.05, "leaves passed: {:.3} ({counts:?})", share("leaves", 1));
}

/// Leaves just beside an apple at about its depth, hidden from the camera by the apple
/// itself (parallax: their returns are uncoloured), with a seen leaf in front of the apple's
/// other side, so no background bounds the sphere there. Within the range noise the hidden
/// leaves lie where a shifted, bigger sphere's surface would be: taken as the fruit's at even
/// odds they pull the fit onto them; at `refine.uncoloured_fruit_prior` (0.25) it stays near.
#[test]
fn a_fit_does_not_slide_onto_uncoloured_leaves_beside_the_apple() {
    let origin = Vector3::zeros();
    let (centre, r) = (Vector3::new(0.0, 0.0, 0.6), 0.037);
    let discs = [
        // Hidden leaves 1 cm in front of the apple's centre, reaching 5 cm beyond its rim on +x.
        (Vector3::new(0.05, 0.0, 0.59), 0.04, ReturnColour::Unknown),
        (Vector3::new(-0.05, 0.0, 0.54), 0.035, ReturnColour::Other),
    ];
    // The worst centre and diameter errors (mm) over four noisy scans. Without the leaf gap:
    // the seen leaf, 2.3 cm in front of the apple's surface, then bounds the sphere on -x, so
    // the uncoloured returns' pull is seen alone (with the shipped 2 sigma gap the seen leaf
    // may lie against the apple, the sphere can grow under it, and the errors are 6.9 / 3.1 mm
    // against 11.5 / 5.9 at even odds).
    let worst_errors = |prior: f64| -> (f64, f64) {
        let p = RefineParams { uncoloured_fruit_prior: prior, leaf_gap_sigmas: 0.0, ..params() };
        let (mut centre_err, mut diameter_err) = (0.0f64, 0.0f64);
        for seed in 0..4 {
            let (xyz, colour) = synthetic_scan_with(origin, &[(centre, r)], &discs, p.range_noise_m, 40 + seed);
            let d = detection(centre + Vector3::new(0.004, 0.003, 0.0), 2.0 * r + 0.006);
            let fit = fit_sphere(&d, &xyz, &colour, origin.into(), &p).expect("rays near the detection");
            centre_err = centre_err.max((Vector3::from(fit.centre) - centre).norm() * 1e3);
            diameter_err = diameter_err.max((fit.diameter - 2.0 * r).abs() * 1e3);
        }
        (centre_err, diameter_err)
    };
    let (even_centre, even_diameter) = worst_errors(0.5);
    let (centre_err, diameter_err) = worst_errors(params().uncoloured_fruit_prior);
    let report = format!("even odds: {even_centre:.1} / {even_diameter:.1} mm; shipped prior: {centre_err:.1} / {diameter_err:.1} mm");
    assert!(even_centre > 9.0, "the scene does pull a fit at even odds: {report}");
    assert!(centre_err < 7.0 && diameter_err < 3.0, "{report}");
    assert!(centre_err < 0.6 * even_centre && diameter_err < 0.5 * even_diameter, "{report}");
}

/// A leaf pressed against an apple covers a third of it, 1.3 cm in front of its surface
/// (inside the 2 cm range noise; patches that follow the surface's curve). Its returns on rays
/// the sphere covers must lie in front of the surface, which that near is only about half
/// likely: each one the sphere covers costs up to ln 2, so without a gap the sphere shrinks
/// off the leaf. With `leaf_gap_sigmas` 2 a leaf may lie that far behind the surface and the
/// fit keeps its size within a millimetre (-0.94 mm: the leaf reaches the rim, where the gap
/// shrinks with the incidence's cosine; -0.08 mm with the gap the same everywhere).
#[test]
fn a_leaf_pressed_against_the_apple_does_not_shrink_the_fit_with_the_leaf_gap() {
    let origin = Vector3::zeros();
    let (centre, r) = (Vector3::new(0.0, 0.0, 0.6), 0.037);
    let mut discs = Vec::new();
    for i in 0..4 {
        for j in 0..7 {
            let (x, y) = (-0.04 + 0.009 * i as f64, -0.036 + 0.012 * j as f64);
            let surface = centre.z - (r * r - x * x - y * y).max(0.0).sqrt();
            discs.push((Vector3::new(x, y, surface - 0.013), 0.008, ReturnColour::Other));
        }
    }
    // The mean signed diameter and the mean centre error (mm) over six noisy scans.
    let errors = |gap: f64| -> (f64, f64) {
        let p = RefineParams { leaf_gap_sigmas: gap, ..params() };
        let (mut signed, mut centre_err) = (0.0, 0.0);
        for seed in 0..6 {
            let (xyz, colour) = synthetic_scan_with(origin, &[(centre, r)], &discs, p.range_noise_m, 60 + seed);
            let d = detection(centre + Vector3::new(0.004, -0.003, 0.003), 2.0 * r + 0.005);
            let fit = fit_sphere(&d, &xyz, &colour, origin.into(), &p).expect("rays near the detection");
            signed += (fit.diameter - 2.0 * r) * 1e3 / 6.0;
            centre_err += (Vector3::from(fit.centre) - centre).norm() * 1e3 / 6.0;
        }
        (signed, centre_err)
    };
    let (without, without_centre) = errors(0.0);
    let (with, with_centre) = errors(2.0);
    let report = format!("signed diameter / centre error: no gap {without:+.2} / {without_centre:.2} mm, gap 2 sigma {with:+.2} / {with_centre:.2} mm");
    eprintln!("{report}");
    assert!(without < -2.0, "the leaf does shrink a fit without the gap: {report}");
    assert!(with.abs() < 1.5 && with.abs() < 0.5 * without.abs(), "{report}");
    assert!(with_centre < without_centre, "{report}");
}

/// A fit that ends far smaller than the detection is not trusted, however whole it was seen:
/// in the trials such a sphere had shrunk onto a patch of an apple's surface, where every ray
/// it covers sees fruit. Here the rays show a 32 mm fruit-coloured sphere under an 82 mm
/// detection: the fit finds it, sees it whole, and the diameter gate alone rejects it.
#[test]
fn a_fit_much_smaller_than_its_detection_is_not_trusted() {
    let p = params();
    let (centre, r) = (Vector3::new(0.01, 0.0, 0.6), 0.016);
    let origin = Vector3::new(0.07, -0.02, 0.0);
    let (xyz, colour) = synthetic_scan(origin, centre, r, None, p.range_noise_m, 3);
    let d = detection(centre + Vector3::new(0.0, 0.0, 0.02), 0.082);
    let fit = fit_sphere(&d, &xyz, &colour, origin.into(), &p).expect("rays near the detection");
    assert!((fit.diameter - 2.0 * r).abs() < 0.01, "the fit finds the small sphere: {:.1} mm", fit.diameter * 1e3);
    assert!(fit.best_visible() >= p.min_visible && fit.support >= p.min_points, "seen whole: {:?}, {} returns", fit.visible, fit.support);
    assert!(!fit.accepted(&p), "{:.1} mm from an 82 mm detection", fit.diameter * 1e3);
    let lenient = RefineParams { max_diameter_change_m: 0.06, ..params() };
    assert!(fit.accepted(&lenient), "without the gate it would be trusted");
}

/// The mean signed diameter error (mm) of fits to `trials` random apples (radius 3–4.7 cm,
/// 55–70 cm from the sensor), each scanned by `scan(origin, centre, radius, rng, trial)` and
/// fitted from a detection 6 mm off with the right diameter; the apples drawn from `rng_seed`.
fn mean_signed_diameter_error_mm(rng_seed: u64, trials: u64, p: &RefineParams, scan: impl Fn(Vector3<f64>, Vector3<f64>, f64, &mut rand::rngs::StdRng, u64) -> (Vec<[f32; 3]>, Vec<ReturnColour>)) -> f64 {
    let mut rng = rand::rngs::StdRng::seed_from_u64(rng_seed);
    let origin = Vector3::new(0.07, -0.02, 0.0);
    let mut signed = 0.0;
    for trial in 0..trials {
        let r = rng.random_range(0.03..0.047);
        let centre = Vector3::new(rng.random_range(-0.02..0.04), rng.random_range(-0.04..0.02), rng.random_range(0.55..0.7));
        let (xyz, colour) = scan(origin, centre, r, &mut rng, trial);
        let d = detection(centre + Vector3::new(0.004, -0.003, 0.004), 2.0 * r);
        let fit = fit_sphere(&d, &xyz, &colour, origin.into(), p).expect("rays near the detection");
        signed += fit.diameter - 2.0 * r;
    }
    1e3 * signed / trials as f64
}

/// The fitted diameter has no bias of its own: over whole apples of every size, at positions
/// that put their rims anywhere between the rays, the signed diameter errors average out.
/// With the soft edge's middle on the radius (no [`edge_shift`]) the fits came out 0.5 mm
/// small on average, whatever the number of rays.
#[test]
fn whole_apples_are_fitted_without_a_diameter_bias() {
    let p = params();
    let trials = 40;
    let bias_mm = mean_signed_diameter_error_mm(11, trials, &p, |origin, centre, r, _, seed| synthetic_scan(origin, centre, r, None, p.range_noise_m, 100 + seed));
    eprintln!("mean signed diameter error over {trials} whole apples: {bias_mm:+.3} mm (edge shift {:.3} mm)", 1e3 * edge_shift(p.range_noise_m));
    assert!(bias_mm.abs() < 0.15, "the fits are biased: {bias_mm:+.3} mm");
}

/// Leaves in front of an apple's rim make its fit grow little: the rays they cover are
/// explained alike whether the sphere covers them or not (a leaf return in front of a surface
/// says nothing about the surface), so a sphere gains nothing by reaching under them. Eight
/// leaves 4 cm in front hide most of the rim; the fits come out about 0.39 mm large on average
/// (the soft edge under a leaf costs the rim's fruit returns and nothing beyond). With the
/// density floor for a return behind the surface applied to leaf returns in front too, each
/// one a sphere covered was a little likelier than not, and they came out 1.07 mm large.
#[test]
fn leaves_over_the_rim_do_not_make_the_fit_grow() {
    let p = params();
    let trials = 40;
    let bias_mm = mean_signed_diameter_error_mm(12, trials, &p, |origin, centre, r, rng, seed| {
        let axis = (centre - origin).normalize();
        let u = axis.cross(&Vector3::y()).normalize();
        let v = axis.cross(&u);
        let front = centre - axis * (r + 0.04);
        let leaves: Vec<_> = (0..8)
            .map(|k| {
                let a = std::f64::consts::TAU * (k as f64 + rng.random_range(0.0..1.0)) / 8.0;
                (front + (u * a.cos() + v * a.sin()) * r * 1.05, 0.45 * r, ReturnColour::Other)
            })
            .collect();
        synthetic_scan_with(origin, &[(centre, r)], &leaves, p.range_noise_m, 300 + seed)
    });
    eprintln!("mean signed diameter error over {trials} apples with leaves over the rim: {bias_mm:+.3} mm");
    assert!(bias_mm.abs() < 0.7, "the fits are biased: {bias_mm:+.3} mm");
}

/// A fruit-coloured patch far in front of an apple (a leaf the image coloured as fruit, a
/// fruit no detection mapped) does not push the fit away: such a return keeps the density
/// floor on a ray the sphere covers, so each costs the sphere a bounded amount. Here a leaf
/// 3 cm in front hides half of the apple and a fruit-coloured patch 7 cm in front (a few dozen
/// returns) lies over the rest: the fits are 2.6 mm off in centre on average, 4.3 mm at worst.
/// With the floor for fruit-coloured returns behind the surface only, the fits moved away
/// from the patch: 4.6 mm on average, 8.6 mm at worst.
#[test]
fn a_fruit_coloured_patch_in_front_does_not_push_the_fit_away() {
    let p = params();
    let origin = Vector3::new(0.07, -0.02, 0.0);
    let trials = 12;
    let mut rng = rand::rngs::StdRng::seed_from_u64(21);
    let (mut worst, mut centre_sum) = ((0.0f64, 0.0f64), 0.0);
    for seed in 0..trials {
        let r = rng.random_range(0.032..0.045);
        let centre = Vector3::new(rng.random_range(-0.02..0.04), rng.random_range(-0.04..0.02), rng.random_range(0.55..0.7));
        let axis = (centre - origin).normalize();
        let u = axis.cross(&Vector3::y()).normalize();
        let v = axis.cross(&u);
        let a = std::f64::consts::TAU * rng.random_range(0.0..1.0);
        let side = u * a.cos() + v * a.sin();
        let leaf = (centre - axis * (r + 0.03) + side * r, r, ReturnColour::Other);
        let patch = (centre - axis * (r + 0.07) - side * 0.45 * r, 0.15 * r, ReturnColour::Fruit);
        let (xyz, colour) = synthetic_scan_with(origin, &[(centre, r)], &[leaf, patch], p.range_noise_m, 500 + seed);
        let d = detection(centre + Vector3::new(0.004, -0.003, 0.004), 2.0 * r);
        let fit = fit_sphere(&d, &xyz, &colour, origin.into(), &p).expect("rays near the detection");
        let errors = ((Vector3::from(fit.centre) - centre).norm() * 1e3, (fit.diameter - 2.0 * r).abs() * 1e3);
        eprintln!("seed {seed}: centre {:.2} mm, diameter {:.2} mm", errors.0, errors.1);
        worst = (worst.0.max(errors.0), worst.1.max(errors.1));
        centre_sum += errors.0;
    }
    let mean = centre_sum / trials as f64;
    assert!(mean < 3.5 && worst.0 < 6.0 && worst.1 < 2.5, "mean centre error {mean:.2} mm; worst centre, diameter error (mm): {worst:.2?}");
}

/// [`fill_uncoloured`] against a brute-force vote over every pair of returns: a random cloud
/// with colours in patches and a third of the returns uncoloured; every return's new colour
/// must be the one the rule gives by comparing it with all the others.
#[test]
fn filling_uncoloured_returns_matches_a_brute_force_neighbour_vote() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let p = RefineParams { fill_radius_rad: 0.01, ..params() };
    let origin = Vector3::new(0.1, -0.2, 0.05);
    let n = 3000;
    let (mut xyz, mut colour) = (Vec::new(), Vec::new());
    for _ in 0..n {
        let dir = Vector3::new(rng.random_range(-0.15..0.15), rng.random_range(-0.15..0.15), 1.0).normalize();
        let range = if dir.x > 0.02 { 0.7 } else { 1.2 } + p.range_noise_m * normal(&mut rng);
        let q = origin + dir * range;
        xyz.push([q.x as f32, q.y as f32, q.z as f32]);
        colour.push(if rng.random::<f64>() < 0.33 {
            ReturnColour::Unknown
        } else if (dir.y * 40.0).sin() + 0.3 * normal(&mut rng) > 0.0 {
            ReturnColour::Fruit
        } else {
            ReturnColour::Other
        });
    }
    let mut filled = colour.clone();
    fill_uncoloured(&mut filled, &xyz, origin.into(), &p);
    let ray = |i: usize| {
        let v = Vector3::new(xyz[i][0] as f64, xyz[i][1] as f64, xyz[i][2] as f64) - origin;
        (v.normalize(), v.norm())
    };
    let mut changed = 0;
    for i in 0..n {
        let expected = if colour[i] != ReturnColour::Unknown {
            colour[i]
        } else {
            let (di, ri) = ray(i);
            let (mut fruit, mut total) = (0, 0);
            for j in (0..n).filter(|&j| colour[j] != ReturnColour::Unknown) {
                let (dj, rj) = ray(j);
                if (dj - di).norm() < p.fill_radius_rad && (rj - ri).abs() < 5.0 * p.range_noise_m {
                    total += 1;
                    fruit += (colour[j] == ReturnColour::Fruit) as usize;
                }
            }
            let share = fruit as f64 / total.max(1) as f64;
            match total {
                0..=2 => ReturnColour::Unknown,
                _ if share >= FILL_MIN_AGREEMENT => ReturnColour::Fruit,
                _ if 1.0 - share >= FILL_MIN_AGREEMENT => ReturnColour::Other,
                _ => ReturnColour::Unknown,
            }
        };
        assert_eq!(filled[i], expected, "return {i}");
        changed += (filled[i] != colour[i]) as usize;
    }
    assert!(changed > 200, "the cloud does exercise the fill: {changed} returns filled");
}

/// Uncoloured returns scattered over an apple and the wall behind it (what range noise and
/// the occlusion test do) take their surface's colour; a patch of the apple that is all
/// uncoloured (hidden from the camera by a leaf the Lidar does not see) stays uncoloured in
/// its middle, where no coloured return is near.
#[test]
fn scattered_uncoloured_returns_take_their_surfaces_colour_and_a_hidden_patch_stays_uncoloured() {
    let p = RefineParams { fill_radius_rad: 0.004, ..params() };
    let origin = Vector3::zeros();
    let (centre, r) = (Vector3::new(0.0, 0.0, 0.7), 0.04);
    let (xyz, truth) = synthetic_scan(origin, centre, r, None, p.range_noise_m, 9);
    let mut rng = rand::rngs::StdRng::seed_from_u64(9);
    let patch = |q: &[f32; 3]| {
        let d = Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64).normalize();
        (d.x - 0.02).hypot(d.y) < 0.015
    };
    let colour: Vec<ReturnColour> = xyz.iter().zip(&truth).map(|(q, t)| if patch(q) || rng.random::<f64>() < 0.25 { ReturnColour::Unknown } else { *t }).collect();
    let mut filled = colour.clone();
    fill_uncoloured(&mut filled, &xyz, origin.into(), &p);
    let (mut scattered, mut right, mut wrong, mut patch_middle, mut patch_kept) = (0, 0, 0, 0, 0);
    for i in 0..xyz.len() {
        if colour[i] != ReturnColour::Unknown {
            assert_eq!(filled[i], colour[i], "a coloured return keeps its colour");
            continue;
        }
        let d = Vector3::new(xyz[i][0] as f64, xyz[i][1] as f64, xyz[i][2] as f64).normalize();
        if (d.x - 0.02).hypot(d.y) < 0.01 {
            patch_middle += 1;
            patch_kept += (filled[i] == ReturnColour::Unknown) as usize;
        } else if !patch(&xyz[i]) {
            scattered += 1;
            right += (filled[i] == truth[i]) as usize;
            wrong += (filled[i] != truth[i] && filled[i] != ReturnColour::Unknown) as usize;
        }
    }
    let report = format!("scattered {scattered}: {right} given their surface's colour, {wrong} the other; patch middle {patch_middle}: {patch_kept} kept uncoloured");
    eprintln!("{report}");
    assert!(right as f64 > 0.9 * scattered as f64 && (wrong as f64) < 0.02 * scattered as f64, "{report}");
    assert!(patch_middle > 30 && patch_kept == patch_middle, "{report}");
}

/// Leaves just behind an apple make its fit grow little: past the rim a sphere's surface lies
/// about as deep as its centre, so a return from a leaf a centimetre behind that lies within
/// the range noise of where a grown sphere's rim would be. The leaf gap (a return of another
/// colour a little behind the surface still counts as something in front of it) is meant for
/// leaves lying on the face, and it shrinks towards the rim with the cosine of the incidence,
/// so the rays grazing the fit still say where it ends. Here a backdrop of leaves 1 cm behind
/// each apple's centre fills the ring around it: the fits come out 0.76 mm large on average,
/// 2.77 mm with the gap the same over the whole disc. (Within 2 cm of range noise such a leaf
/// return costs a sphere that covers it about a nat, not the 4.6 of one far behind.)
#[test]
fn leaves_just_behind_the_apple_do_not_make_the_fit_grow() {
    let p = params();
    let trials = 40;
    let bias_mm = mean_signed_diameter_error_mm(13, trials, &p, |origin, centre, r, _, seed| {
        let axis = (centre - origin).normalize();
        synthetic_scan_with(origin, &[(centre, r)], &[(centre + axis * 0.01, 3.0 * r, ReturnColour::Other)], p.range_noise_m, 500 + seed)
    });
    eprintln!("mean signed diameter error over {trials} apples before leaves 1 cm behind their centre: {bias_mm:+.3} mm");
    assert!(bias_mm.abs() < 1.2, "the fits are biased: {bias_mm:+.3} mm");
}

/// Fits to the simulator's canopy have no diameter bias of their own: its apples scanned from
/// the scan path's three poses, ten scans each (the rosette's own rays, 2 cm range noise),
/// every return coloured by what it hit, and each apple the Lidar saw well fitted from a
/// prior 6 mm off with the right diameter, its neighbours the other apples. Over 76 fits in
/// 12 scenes the mean signed diameter error is +0.12 mm (median +0.20); with the leaf gap the
/// same over the whole disc it was +0.82 mm (median +0.80): returns from the leaves just
/// around and behind an apple let the sphere grow onto them, which is how the closed-loop
/// trials' fits came out large.
#[test]
fn fits_to_simulated_canopy_scans_are_not_biased_large() {
    use ff3d::sim::world::Kind;
    let config = ff3d::sim::scenario::SimConfig::default();
    let p = params();
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let mut signed_mm = Vec::new();
    for seed in 7006..7018u64 {
        let session = ff3d::sim::scenario::Session::new(&config, seed).unwrap();
        let apples = &session.scene.apples;
        let priors: Vec<Vector3<f64>> = apples.iter().map(|a| a.centre.coords + Vector3::new(0.004, -0.003, 0.004)).collect();
        let mut views: Vec<Vec<ViewRays>> = vec![Vec::new(); apples.len()];
        let mut apple_returns = vec![0usize; apples.len()];
        for (pose_index, pose) in session.scan_path(3).iter().enumerate() {
            let t_base_lidar = pose * session.t_camera_lidar_true;
            let origin = t_base_lidar.translation.vector;
            // Only the rays a fit looks at: those passing within 4 cm of some apple.
            let cones: Vec<(Vector3<f64>, f64)> = apples.iter().map(|a| ((a.centre.coords - origin).normalize(), ((a.radius + 0.04) / (a.centre.coords - origin).norm()).min(1.0).asin().cos())).collect();
            for scan in 0..10u64 {
                let (mut xyz, mut colour) = (Vec::new(), Vec::new());
                for d in ff3d::sim::sensors::lidar_directions(&config.lidar, seed * 64 + pose_index as u64 * 10 + scan).unwrap() {
                    let dir = t_base_lidar.rotation * d.normalize();
                    if !cones.iter().any(|(axis, cos)| dir.dot(axis) > *cos) {
                        continue;
                    }
                    let Some(hit) = session.scene.world.cast(nalgebra::Point3::from(origin).cast::<f32>(), dir.cast::<f32>(), 8.0) else { continue };
                    let kind = hit.primitive.map(|k| session.scene.world.primitives[k as usize].kind);
                    if let (Some(Kind::Apple(i)), 0) = (kind, scan) {
                        apple_returns[i as usize] += 1;
                    }
                    let p = origin + dir * (hit.t as f64 + p.range_noise_m * normal(&mut rng));
                    xyz.push([p.x as f32, p.y as f32, p.z as f32]);
                    colour.push(if matches!(kind, Some(Kind::Apple(_))) { ReturnColour::Fruit } else { ReturnColour::Other });
                }
                for (i, a) in apples.iter().enumerate() {
                    let sel = ViewRays::select(&xyz, &colour, origin, priors[i], reach(2.0 * a.radius) + 0.01, p.range_noise_m);
                    match views[i].last_mut() {
                        Some(last) if last.same_pose(&sel) => last.merge(sel),
                        _ => views[i].push(sel),
                    }
                }
            }
        }
        for (i, a) in apples.iter().enumerate() {
            // Seen well: 150 returns on the apple in one pose's first scan.
            if apple_returns[i] < 150 {
                continue;
            }
            let origins: Vec<Vector3<f64>> = views[i].iter().map(|v| v.origin()).collect();
            let neighbours = Neighbour::near(apples.iter().map(|b| (b.centre.coords.into(), 2.0 * b.radius)), i, priors[i], reach(2.0 * a.radius), &origins);
            if let Some(fit) = fit_sphere_views(&views[i], priors[i], 2.0 * a.radius, &neighbours, &p).filter(|f| f.accepted(&p)) {
                signed_mm.push(1e3 * (fit.diameter - 2.0 * a.radius));
            }
        }
    }
    let mean = signed_mm.iter().sum::<f64>() / signed_mm.len() as f64;
    signed_mm.sort_by(f64::total_cmp);
    let median = signed_mm[signed_mm.len() / 2];
    eprintln!("{} fits to simulated canopy scans: signed diameter error mean {mean:+.3} mm, median {median:+.3} mm", signed_mm.len());
    assert!(signed_mm.len() > 50, "only {} apples fitted", signed_mm.len());
    assert!(mean.abs() < 0.35 && median.abs() < 0.4, "the fits are biased: mean {mean:+.3} mm, median {median:+.3} mm");
}
