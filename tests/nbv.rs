//! Obstacle Gaussians, closed-form occlusion integrals, the NBV planner and the fruit map,
//! each against an independent computation.

use ff3d::mapping::{BaseDetection, FruitMap, MapParams, MergeMode};
use ff3d::nbv::gaussian::{collision_index, fit_gaussians, Gaussian, ObstacleMap, ObstacleParams};
use ff3d::nbv::occlusion::{line_integral, segment_integral_grad, FruitTarget, OcclusionField};
use ff3d::geometry::look_at;
use ff3d::nbv::frame::{FieldOfView, FrameTerm};
use ff3d::nbv::occlusion::VisibilityModel;
use ff3d::nbv::planner::{information_gain, novelty_weight, plan, shoulder, Constraints, Framing, NbvParams, NbvStatus, Novelty, PlannerFruit, Robot};
use ff3d::sensor::camera::CameraModel;
use ff3d::nbv::ur5;
use nalgebra::{Isometry3, Matrix3, Point3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};

fn random_gaussian(rng: &mut impl Rng, centre: Vector3<f64>, spread: f64) -> Gaussian {
    let mean = centre + Vector3::new(rng.random_range(-spread..spread), rng.random_range(-spread..spread), rng.random_range(-spread..spread));
    let rot = UnitQuaternion::from_euler_angles(rng.random_range(-3.0..3.0), rng.random_range(-1.5..1.5), rng.random_range(-3.0..3.0));
    let scales = Vector3::new(rng.random_range(0.004..0.05), rng.random_range(0.004..0.05), rng.random_range(0.004..0.05));
    Gaussian::from_rotation_scales(mean, rot, scales).unwrap()
}

/// Composite Gauss–Legendre (5 points per panel) of the Gaussian along o + t·d, t in [t0, t1].
fn numeric_integral(g: &Gaussian, o: &Vector3<f64>, d: &Vector3<f64>, t0: f64, t1: f64, panels: usize) -> f64 {
    let x = [0.0, -0.538_469_310_105_683_1, 0.538_469_310_105_683_1, -0.906_179_845_938_664, 0.906_179_845_938_664];
    let w = [0.568_888_888_888_888_9, 0.478_628_670_499_366_5, 0.478_628_670_499_366_5, 0.236_926_885_056_189_1, 0.236_926_885_056_189_1];
    let h = (t1 - t0) / panels as f64;
    let mut sum = 0.0;
    for p in 0..panels {
        let mid = t0 + (p as f64 + 0.5) * h;
        for k in 0..5 {
            let t = mid + 0.5 * h * x[k];
            sum += 0.5 * h * w[k] * g.value(&(o + d * t));
        }
    }
    sum
}

#[test]
fn closed_form_line_integral_matches_dense_numerical_integration() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    let mut worst: f64 = 0.0;
    for _ in 0..300 {
        let g = random_gaussian(&mut rng, Vector3::new(0.8, 0.0, 0.3), 0.1);
        let o = Vector3::new(rng.random_range(0.0..0.4), rng.random_range(-0.4..0.4), rng.random_range(0.0..0.6));
        // Aim near the Gaussian so the integral is not negligible, with a random length.
        let aim = g.mean + Vector3::new(rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05));
        let d = aim - o;
        let (t0, t1) = (rng.random_range(-0.2..0.3), rng.random_range(0.5..1.5));
        let exact = line_integral(&g, &o, &d, t0, t1);
        let numeric = numeric_integral(&g, &o, &d, t0, t1, 4000);
        if numeric > 1e-12 {
            worst = worst.max((exact - numeric).abs() / numeric);
        } else {
            assert!(exact.abs() < 1e-12, "exact {exact} numeric {numeric}");
        }
    }
    assert!(worst <= 1e-6, "worst relative difference {worst:e}");
}

#[test]
fn occlusion_gradient_matches_finite_differences() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let gaussians: Vec<Gaussian> = (0..40).map(|_| random_gaussian(&mut rng, Vector3::new(0.7, 0.0, 0.3), 0.08)).collect();
    let field = OcclusionField::new(gaussians, f64::INFINITY);
    for _ in 0..20 {
        let fruit = FruitTarget { center: Vector3::new(rng.random_range(0.8..0.9), rng.random_range(-0.05..0.05), rng.random_range(0.25..0.35)), radius: 0.04 };
        let p = Vector3::new(rng.random_range(0.2..0.4), rng.random_range(-0.2..0.2), rng.random_range(0.1..0.5));
        let (value, grad) = field.raw_occlusion_grad(&p, &fruit);
        assert!((value - field.raw_occlusion_all(&p, &fruit)).abs() <= 1e-12 * (1.0 + value));
        let h = 1e-6;
        for k in 0..3 {
            let mut e = Vector3::zeros();
            e[k] = h;
            let fd = (field.raw_occlusion_all(&(p + e), &fruit) - field.raw_occlusion_all(&(p - e), &fruit)) / (2.0 * h);
            assert!((fd - grad[k]).abs() <= 1e-5 * (1.0 + grad.norm()), "axis {k}: analytic {} finite difference {fd}", grad[k]);
        }
    }
    // The partial derivatives of one segment integral too (o, u, s1 independently).
    let g = random_gaussian(&mut rng, Vector3::new(0.5, 0.0, 0.2), 0.02);
    let o = Vector3::new(0.1, 0.05, 0.1);
    let u = (g.mean - o).normalize() + Vector3::new(0.01, -0.02, 0.015);
    let s1 = 0.45;
    let (_, d_o, d_u, d_s1) = segment_integral_grad(&g, &o, &u, s1);
    // With u not unit, the integral is over t of g(o + t u) (no length factor): line_integral.
    let f = |o: &Vector3<f64>, u: &Vector3<f64>, s1: f64| line_integral(&g, o, u, 0.0, s1);
    let h = 1e-6;
    for k in 0..3 {
        let mut e = Vector3::zeros();
        e[k] = h;
        assert!(((f(&(o + e), &u, s1) - f(&(o - e), &u, s1)) / (2.0 * h) - d_o[k]).abs() < 1e-6);
        assert!(((f(&o, &(u + e), s1) - f(&o, &(u - e), s1)) / (2.0 * h) - d_u[k]).abs() < 1e-6);
    }
    assert!(((f(&o, &u, s1 + h) - f(&o, &u, s1 - h)) / (2.0 * h) - d_s1).abs() < 1e-6);
}

#[test]
fn culling_keeps_the_integral_within_its_bound() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(9);
    let gaussians: Vec<Gaussian> = (0..1500).map(|_| random_gaussian(&mut rng, Vector3::new(1.0, 0.0, 0.3), 0.35)).collect();
    let k = 5.0;
    let field = OcclusionField::new(gaussians.clone(), k);
    for _ in 0..30 {
        let fruit = FruitTarget { center: Vector3::new(rng.random_range(0.9..1.2), rng.random_range(-0.3..0.3), rng.random_range(0.1..0.5)), radius: 0.035 };
        let p = Vector3::new(0.3, rng.random_range(-0.3..0.3), rng.random_range(0.1..0.5));
        let culled = field.raw_occlusion(&p, &fruit);
        let all = field.raw_occlusion_all(&p, &fruit);
        // Each culled Gaussian's integrand is below exp(−k²/2) on the whole segment.
        let bound = gaussians.len() as f64 * (-k * k / 2.0f64).exp() * (fruit.center - p).norm();
        assert!(culled <= all + 1e-15 && all - culled <= bound, "culled {culled} all {all} bound {bound}");
    }
}

#[test]
fn gaussian_fit_recovers_a_known_covariance_and_merges_incrementally() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let truth = Gaussian::from_rotation_scales(Vector3::new(0.52, 0.11, 0.33), UnitQuaternion::from_euler_angles(0.3, -0.2, 0.9), Vector3::new(0.012, 0.006, 0.003)).unwrap();
    let l = truth.cov.cholesky().unwrap().l();
    let normal = |rng: &mut rand::rngs::StdRng| {
        let (u1, u2): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random_range(0.0..1.0));
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    };
    let points: Vec<Vector3<f64>> = (0..20000).map(|_| truth.mean + l * Vector3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng))).collect();
    // One big voxel so every point lands in it.
    let params = ObstacleParams { voxel_size: 1.0, min_points: 5, min_scale: 0.001 };
    let fitted = fit_gaussians(&points, &params);
    assert_eq!(fitted.len(), 1);
    assert!((fitted[0].mean - truth.mean).norm() < 3e-4);
    assert!((fitted[0].cov - truth.cov).abs().max() < 0.05 * truth.cov.abs().max());
    // Σ = R S Sᵀ Rᵀ reproduces the fitted covariance.
    let r = fitted[0].rotation.to_rotation_matrix().into_inner();
    let s = Matrix3::from_diagonal(&fitted[0].scales);
    assert!((r * s * s * r.transpose() - fitted[0].cov).abs().max() < 1e-12);
    // Two views' halves merged incrementally give what all the points give at once.
    let mut map = ObstacleMap::new(params.clone());
    map.add_points(&points[..7000]);
    map.add_points(&points[7000..]);
    let merged = map.gaussians();
    assert!((merged[0].mean - fitted[0].mean).norm() < 1e-12 && (merged[0].cov - fitted[0].cov).abs().max() < 1e-12);
    // Scales are floored; few points give nothing; non-finite points are skipped.
    let flat: Vec<Vector3<f64>> = (0..50).map(|i| Vector3::new(0.01 * (i % 7) as f64 / 7.0, 0.01 * (i / 7) as f64 / 7.0, 0.0)).collect();
    let g = &fit_gaussians(&flat, &ObstacleParams { voxel_size: 1.0, min_points: 5, min_scale: 0.002 })[0];
    assert!(g.scales.min() >= 0.002 - 1e-15);
    assert!(fit_gaussians(&flat[..4], &ObstacleParams { voxel_size: 1.0, min_points: 5, min_scale: 0.002 }).is_empty());
    let mut m = ObstacleMap::new(params);
    assert_eq!(m.add_points(&[Vector3::new(f64::NAN, 0.0, 0.0), Vector3::new(0.0, 0.0, 0.0)]), 1);
    // The collision index is the mean of the Gaussians' values; 1/n at an isolated mean.
    let two = [truth.clone(), Gaussian::from_rotation_scales(Vector3::new(5.0, 5.0, 5.0), UnitQuaternion::identity(), Vector3::new(0.01, 0.01, 0.01)).unwrap()];
    assert!((collision_index(&two, &truth.mean) - 0.5).abs() < 1e-12);
}

fn robot() -> Robot {
    let cfg = ff3d::sim::scenario::SimConfig::default();
    Robot { t_tool0_camera: ff3d::sim::scenario::t_tool0_camera(&cfg.rig), limits: ur5::JointLimits::default(), fov: None }
}

/// ∇f at `p` by central differences of step `h`.
fn central_difference(f: impl Fn(&Vector3<f64>) -> f64, p: &Vector3<f64>, h: f64) -> Vector3<f64> {
    Vector3::from_fn(|k, _| {
        let mut e = Vector3::zeros();
        e[k] = h;
        (f(&(p + e)) - f(&(p - e))) / (2.0 * h)
    })
}

/// The trials' initial camera pose (the scan path's one view) and the UR5 joints holding it.
fn initial_camera() -> (Isometry3<f64>, ur5::Joints) {
    let cfg = ff3d::sim::scenario::SimConfig::default();
    let session = ff3d::sim::scenario::Session::new(&cfg, 0).unwrap();
    let joints = session.reach(&session.scan_path(1)[0], &ur5::HOME).unwrap();
    (session.camera_at(&joints), joints)
}

/// A 7 cm fruit no view has measured yet.
fn unseen_fruit(id: u32, center: Vector3<f64>) -> PlannerFruit {
    PlannerFruit { id, target: FruitTarget { center, radius: 0.035 }, seen_occlusion_m: f64::INFINITY, sphere_fit: false, seen_from: Vec::new() }
}

/// A canopy of Gaussians in front of the robot with fruits inside it.
fn canopy(seed: u64, n: usize) -> (Vec<Gaussian>, Vec<PlannerFruit>) {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let gaussians: Vec<Gaussian> = (0..n)
        .map(|_| {
            let mean = Vector3::new(rng.random_range(0.85..1.25), rng.random_range(-0.4..0.4), rng.random_range(0.0..0.6));
            let rot = UnitQuaternion::from_euler_angles(rng.random_range(-3.0..3.0), rng.random_range(-1.5..1.5), rng.random_range(-3.0..3.0));
            Gaussian::from_rotation_scales(mean, rot, Vector3::new(rng.random_range(0.005..0.02), rng.random_range(0.005..0.02), 0.004)).unwrap()
        })
        .collect();
    let fruits = (0..9)
        .map(|i| unseen_fruit(i, Vector3::new(rng.random_range(0.9..1.15), rng.random_range(-0.3..0.3), rng.random_range(0.1..0.5))))
        .collect();
    (gaussians, fruits)
}

#[test]
fn planner_returns_only_constrained_poses_the_ik_accepts() {
    let robot = robot();
    let cfg = ff3d::sim::scenario::SimConfig::default();
    let session = ff3d::sim::scenario::Session::new(&cfg, 0).unwrap();
    let pose = session.scan_path(1)[0];
    let joints = session.reach(&pose, &ur5::HOME).unwrap();
    let camera = session.camera_at(&joints);
    for (seed, model) in [(1, "paper"), (2, "beer_lambert"), (3, "paper"), (4, "beer_lambert")] {
        let mut params = ff3d::params::Params::default();
        params.nbv.model = model.into();
        let params = params.nbv.to_nbv().unwrap();
        let (gaussians, fruits) = canopy(seed, 600);
        let field = OcclusionField::new(gaussians, params.cull_sigma);
        let r = plan(&field, &fruits, &camera, &joints, &robot, &params);
        assert_eq!(r.status, NbvStatus::Optimised, "seed {seed}");
        assert!(r.reachable && r.starts >= 2 && r.iterations > 0);
        let targets: Vec<FruitTarget> = r.targets.iter().map(|i| fruits[*i].target).collect();
        let centroid = targets.iter().map(|t| t.center).sum::<Vector3<f64>>() / targets.len() as f64;
        let all: Vec<FruitTarget> = fruits.iter().map(|f| f.target).collect();
        let cons = Constraints::new(&params, &field, &all, Some(centroid));
        let p = r.camera_pose.translation.vector;
        assert_eq!(cons.violation(&p), None, "seed {seed}: the returned pose breaks a constraint");
        // The joints hold exactly that camera pose.
        let held = ur5::forward(&r.joints) * robot.t_tool0_camera;
        assert!((held.translation.vector - p).norm() < 1e-7 && held.rotation.angle_to(&r.camera_pose.rotation) < 1e-7);
        assert!(r.ig_after.is_finite() && r.ig_before.is_finite());
        assert_eq!(r.occlusion_after.len(), r.targets.len());
    }
}

/// Trial seed 7028's geometry: five fruits about a metre from the UR5's shoulder, in a canopy
/// (its occlusion field, the fruits, their targets and centroid).
fn narrow_cap_scene(cull_sigma: f64) -> (OcclusionField, Vec<PlannerFruit>, Vec<FruitTarget>, Vector3<f64>) {
    let mut rng = rand::rngs::StdRng::seed_from_u64(28);
    let centre = Vector3::new(0.95, -0.32, 0.2);
    let gaussians: Vec<Gaussian> = (0..300).map(|_| random_gaussian(&mut rng, centre + Vector3::new(0.15, 0.0, 0.05), 0.2)).collect();
    let fruits: Vec<PlannerFruit> = (0..5)
        .map(|i| unseen_fruit(i, centre + Vector3::new(rng.random_range(-0.05..0.05), rng.random_range(-0.15..0.15), rng.random_range(-0.1..0.1))))
        .collect();
    let all: Vec<FruitTarget> = fruits.iter().map(|f| f.target).collect();
    let centroid = all.iter().map(|t| t.center).sum::<Vector3<f64>>() / all.len() as f64;
    (OcclusionField::new(gaussians, cull_sigma), fruits, all, centroid)
}

#[test]
fn the_planner_finds_the_narrow_feasible_cap_when_the_targets_are_near_the_end_of_the_reach() {
    // Trial seed 7028's targets: about a metre from the shoulder, so the view sphere meets the
    // UR5's reach in a small cap, partly below the floor, that the sparse start sample misses.
    let robot = robot();
    let (camera, joints) = initial_camera();
    let params = NbvParams::default();
    let (field, fruits, all, centroid) = narrow_cap_scene(params.cull_sigma);
    let cons = Constraints::new(&params, &field, &all, Some(centroid));
    // The case at hand: neither the current camera nor any of the usual starts is feasible.
    let p0 = camera.translation.vector;
    assert!(cons.violation(&p0).is_some());
    assert!(cons.violation(&Vector3::new(f64::NAN, 0.0, 0.5)).unwrap().contains("not finite"), "a NaN position breaks every constraint");
    let sparse = ff3d::nbv::planner::sphere_directions(params.starts as usize * 4);
    assert!(sparse.iter().all(|d| cons.violation(&(centroid + d * params.view_distance_m)).is_some()));
    let r = plan(&field, &fruits, &camera, &joints, &robot, &params);
    assert_eq!(r.status, NbvStatus::Optimised, "{} starts", r.starts);
    let p = r.camera_pose.translation.vector;
    assert_eq!(cons.violation(&p), None);
    assert!((p - centroid).norm() >= params.min_target_distance_m - 1e-6);
    let held = ur5::forward(&r.joints) * robot.t_tool0_camera;
    assert!((held.translation.vector - p).norm() < 1e-7 && held.rotation.angle_to(&r.camera_pose.rotation) < 1e-7);
}

#[test]
fn a_sphere_fitted_fruit_is_no_target_unless_skip_fitted_is_off() {
    let robot = robot();
    let joints = ur5::HOME;
    let camera = ur5::forward(&joints) * robot.t_tool0_camera;
    let (gaussians, mut fruits) = canopy(11, 600);
    // A low threshold, so that most fruits of this sparse canopy count as hidden.
    let mut params = NbvParams { occlusion_threshold_m: 1e-4, skip_fitted: true, ..Default::default() };
    let field = OcclusionField::new(gaussians, params.cull_sigma);
    let before = plan(&field, &fruits, &camera, &joints, &robot, &params).under_observed;
    assert!(before.len() >= 4 && before.len() < fruits.len(), "the canopy hides too few or all fruits: {before:?}");
    // Half the hidden fruits have a trusted fit, and one fruit already seen clearly has too.
    let fitted: Vec<usize> = before.iter().copied().step_by(2).collect();
    for i in &fitted {
        fruits[*i].sphere_fit = true;
    }
    if let Some(clear) = (0..fruits.len()).find(|i| !before.contains(i)) {
        fruits[clear].sphere_fit = true;
    }
    let after = plan(&field, &fruits, &camera, &joints, &robot, &params).under_observed;
    let expected: Vec<usize> = before.iter().copied().filter(|i| !fitted.contains(i)).collect();
    assert_eq!(after, expected);
    params.skip_fitted = false;
    assert_eq!(plan(&field, &fruits, &camera, &joints, &robot, &params).under_observed, before, "the paper's occlusion test alone");
    // Every hidden fruit fitted: nothing left to observe, and the view is planned for all.
    params.skip_fitted = true;
    for i in &before {
        fruits[*i].sphere_fit = true;
    }
    let r = plan(&field, &fruits, &camera, &joints, &robot, &params);
    assert_eq!((r.status, r.under_observed.len(), r.targets.len()), (NbvStatus::NothingToObserve, 0, fruits.len()));
}

/// The simulator's camera (1280x720, f 910 px) and its field of view.
fn sim_camera() -> (CameraModel, FieldOfView) {
    let m = CameraModel::pinhole(1280, 720, 910.0, 910.0, 639.5, 359.5);
    (m.clone(), FieldOfView::from_camera(&m))
}

#[test]
fn the_edge_ratio_agrees_with_the_pinhole_projection_of_the_look_at_pose() {
    let (m, fov) = sim_camera();
    let mut rng = rand::rngs::StdRng::seed_from_u64(21);
    let (mut inside, mut outside) = (0, 0);
    for _ in 0..2000 {
        let eye = Vector3::new(rng.random_range(0.2..0.6), rng.random_range(-0.4..0.4), rng.random_range(0.1..0.8));
        let look = Vector3::new(rng.random_range(0.9..1.2), rng.random_range(-0.3..0.3), rng.random_range(0.1..0.6));
        let target = look + Vector3::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5));
        let pose = look_at(Point3::from(eye), Point3::from(look));
        let c = (pose.inverse() * Point3::from(target)).coords;
        let r = fov.edge_ratio_looking_at(&eye, &look, &target);
        assert!((r - fov.edge_ratio(&c)).abs() < 1e-9 * r.max(1.0) || r == fov.edge_ratio(&c));
        // Within the rounded rectangle the target projects into the image; on the image's
        // axes the ratio is the pixel's distance from the centre over the half-size.
        match m.project([c.x, c.y, c.z], 1e-9) {
            Some((u, v)) => {
                let in_image = m.pixel_of(u, v).is_some();
                assert_eq!(fov.contains(&c), in_image, "pixel ({u:.3}, {v:.3})");
                if r < 1.0 {
                    assert!(in_image, "ratio {r} but pixel ({u:.1}, {v:.1}) is outside the image");
                    inside += 1;
                } else {
                    outside += 1;
                }
                let (du, dv) = ((u - m.cx).abs() / 640.0, (v - m.cy).abs() / 360.0);
                assert!(r >= du.max(dv) - 1e-9 && r <= du.max(dv) * 2f64.powf(0.125) + 1e-9, "ratio {r}, pixel ({u:.1}, {v:.1})");
            }
            None => assert!(r.is_infinite(), "a point behind the camera has ratio {r}"),
        }
    }
    assert!(inside > 200 && outside > 200, "{inside} inside, {outside} outside");
    // The look-at point is the image centre; the middle of the right edge is exactly 1.
    let (eye, look) = (Vector3::new(0.3, 0.1, 0.4), Vector3::new(1.0, -0.1, 0.3));
    assert!(fov.edge_ratio_looking_at(&eye, &look, &look) < 1e-12);
    assert!((fov.edge_ratio(&Vector3::new(640.0 / 910.0 * 0.7, 0.0, 0.7)) - 1.0).abs() < 1e-12);
    assert!((fov.edge_ratio(&Vector3::new(0.0, -360.0 / 910.0 * 0.7, 0.7)) - 1.0).abs() < 1e-12);
}

#[test]
fn the_framed_information_gain_gradient_matches_finite_differences() {
    let (_, fov) = sim_camera();
    let (gaussians, fruits) = canopy(5, 400);
    let field = OcclusionField::new(gaussians, 5.0);
    let targets: Vec<FruitTarget> = fruits.iter().map(|f| f.target).collect();
    let look = targets.iter().map(|t| t.center).sum::<Vector3<f64>>() / targets.len() as f64;
    let framing = Framing { term: FrameTerm { fov, edge: 0.9 }, look_at: look };
    let mut rng = rand::rngs::StdRng::seed_from_u64(8);
    let mut tested = 0;
    for model in [VisibilityModel::Paper, VisibilityModel::BeerLambert { extinction_per_m: 100.0 }] {
        for _ in 0..40 {
            let p = look + Vector3::new(rng.random_range(-0.55..-0.35), rng.random_range(-0.3..0.3), rng.random_range(-0.2..0.3));
            let (ig, grad) = information_gain(&field, &model, &targets, &p, Some(&framing), None);
            let (plain, _) = information_gain(&field, &model, &targets, &p, None, None);
            assert!(ig <= plain + 1e-12, "the weights are at most 1");
            let h = 1e-4;
            let numeric = central_difference(|x| information_gain(&field, &model, &targets, x, Some(&framing), None).0, &p, h);
            if numeric.norm() > 1e-3 {
                tested += 1;
                assert!((grad - numeric).norm() <= 1e-3 * numeric.norm() + 1e-6, "at {p:?}: analytic {grad:?}, numeric {numeric:?}");
            }
        }
    }
    assert!(tested > 40, "only {tested} positions with a gradient");
}

#[test]
fn the_frame_term_keeps_the_targets_in_the_image() {
    let (cam, fov) = sim_camera();
    let framed_robot = Robot { fov: Some(fov), ..robot() };
    let (camera, joints) = initial_camera();
    let mut planned = (0, 0, 0);
    for seed in 1..=6 {
        // Fruits spread taller than the frame is high at the nearest allowed distance.
        let (gaussians, mut fruits) = canopy(seed, 600);
        for (i, f) in fruits.iter_mut().enumerate() {
            f.target.center.z = 0.05 + 0.6 * i as f64 / 8.0;
        }
        let field = OcclusionField::new(gaussians, 5.0);
        // A low threshold, so that most fruits of this sparse canopy are targets; views from
        // 0.55 m (the default before session 19), where the fruits stand taller than the
        // frame: from the default metre back the blind plan already frames them all.
        let params = NbvParams { occlusion_threshold_m: 1e-4, min_target_distance_m: 0.55, view_distance_m: 0.65, ..Default::default() };
        let blind = plan(&field, &fruits, &camera, &joints, &framed_robot, &params);
        let framed = plan(&field, &fruits, &camera, &joints, &framed_robot, &NbvParams { frame_edge: Some(0.9), ..params.clone() });
        assert_eq!(blind.status, NbvStatus::Optimised, "seed {seed}: {} starts, {} iterations, {} failures, ig {} {}", blind.starts, blind.iterations, blind.solver_failures, blind.ig_before, blind.ig_after);
        assert_eq!(framed.status, NbvStatus::Optimised, "seed {seed}: {} starts, {} iterations, {} failures, ig {} {} at {:?}", framed.starts, framed.iterations, framed.solver_failures, framed.ig_before, framed.ig_after, framed.camera_pose.translation);
        // It counts the targets outside the image at the pose it returns, as projected.
        let outside = |r: &ff3d::nbv::planner::NbvResult| {
            let n = r
                .targets
                .iter()
                .filter(|i| {
                    let c = r.camera_pose.inverse() * Point3::from(fruits[**i].target.center);
                    cam.project([c.x, c.y, c.z], 1e-9).and_then(|(u, v)| cam.pixel_of(u, v)).is_none()
                })
                .count();
            assert_eq!(r.targets_outside_frame, Some(n));
            n
        };
        planned.0 += framed.targets.len();
        planned.1 += outside(&blind);
        planned.2 += outside(&framed);
        let held = ur5::forward(&framed.joints) * framed_robot.t_tool0_camera;
        assert!((held.translation.vector - framed.camera_pose.translation.vector).norm() < 1e-7);
    }
    // The canopy is wider than the frame at the nearest allowed distance: the paper's gain
    // leaves targets outside; the frame term brings (nearly) all of them in.
    assert!(planned.1 > planned.2 && planned.2 * 20 <= planned.0, "targets {}, outside blind {}, framed {}", planned.0, planned.1, planned.2);
    // Without a known field of view there is neither a term nor a count.
    let (gaussians, fruits) = canopy(1, 600);
    let field = OcclusionField::new(gaussians, 5.0);
    let r = plan(&field, &fruits, &camera, &joints, &robot(), &NbvParams { frame_edge: Some(0.9), ..Default::default() });
    assert_eq!(r.targets_outside_frame, None);
}

#[test]
fn planner_falls_back_to_the_current_pose_when_nothing_is_feasible() {
    let robot = robot();
    let joints = ur5::HOME;
    let camera = ur5::forward(&joints) * robot.t_tool0_camera;
    let (gaussians, fruits) = canopy(7, 200);
    let field = OcclusionField::new(gaussians, 5.0);
    // A reach shell thinner than anything the view sphere or the current pose satisfies.
    let params = NbvParams { height_min_m: 5.0, height_max_m: 6.0, ..Default::default() };
    let r = plan(&field, &fruits, &camera, &joints, &robot, &params);
    assert_eq!(r.status, NbvStatus::FallbackCurrent);
    assert_eq!(r.joints, joints);
    assert_eq!(r.camera_pose, camera);
    // A step from inside a stand-off region is an infeasible program: clarabel's status is
    // reported as an error, not a pose.
    let params = NbvParams::default();
    let cons = Constraints { params: &params, keep_away: vec![(Vector3::new(0.5, 0.0, 0.3), params.standoff_m)] };
    let p = Vector3::new(0.5, 0.0, 0.31);
    let e = cons.step(&p, &Vector3::new(1.0, 0.0, 0.0), 0.01).unwrap_err();
    assert!(e.contains("clarabel"), "{e}");
    // A feasible step moves along the gradient and keeps the trust region.
    let p = shoulder() + Vector3::new(0.45, 0.0, 0.1);
    let cons = Constraints { params: &params, keep_away: vec![] };
    let x = cons.step(&p, &Vector3::new(0.0, 1.0, 0.0), 0.05).unwrap();
    assert!((x - p).norm() <= 0.05 + 1e-6 && x.y > p.y + 0.049);
}

fn det(center: [f64; 3], diameter: f64, score: f64) -> BaseDetection {
    BaseDetection { class: 0, center: Vector3::from(center), diameter, size: Vector3::repeat(diameter), score, occlusion: 0.2, refined: false }
}

#[test]
fn the_same_fruit_from_several_views_stays_one_and_touching_apples_stay_two() {
    for merge in [MergeMode::Nms, MergeMode::Fusion] {
        let mut map = FruitMap::new(MapParams { merge, merge_iou: 0.2, refined_weight: 10.0, min_observations: 1, crop_box: None });
        // Two touching 7 cm apples and one more, seen from three views with 1 cm noise.
        let truth = [[1.0, 0.0, 0.3], [1.0, 0.07, 0.3], [1.1, -0.2, 0.4]];
        let noise = [[0.006, -0.004, 0.003], [-0.005, 0.006, -0.004], [0.003, 0.002, -0.006]];
        for (view, n) in noise.iter().enumerate() {
            let dets: Vec<BaseDetection> = truth.iter().enumerate().filter(|(i, _)| !(view == 2 && *i == 2)).map(|(i, t)| det([t[0] + n[0], t[1] + n[1] * (i as f64 - 0.5), t[2] + n[2]], 0.07, 0.6 + 0.1 * view as f64)).collect();
            map.update(&dets, view as u64);
        }
        assert_eq!(map.len(), 3, "{merge:?}");
        let ids: Vec<u32> = map.fruits.iter().map(|f| f.id).collect();
        assert_eq!(ids, vec![1, 2, 3]);
        // Missed in the last view, the third fruit is still there with its two observations.
        let third = map.fruits.iter().find(|f| (f.center[1] + 0.2).abs() < 0.02).unwrap();
        assert_eq!(third.observations, 2);
        assert_eq!(third.last_seen, 1);
        for f in &map.fruits[..2] {
            assert_eq!(f.observations, 3);
            assert!(f.center[1].abs() < 0.02 || (f.center[1] - 0.07).abs() < 0.02);
        }
    }
    // NMS keeps the most confident estimate; fusion averages.
    let mut nms = FruitMap::new(MapParams { merge: MergeMode::Nms, merge_iou: 0.2, refined_weight: 10.0, min_observations: 1, crop_box: None });
    let mut fusion = FruitMap::new(MapParams { merge: MergeMode::Fusion, merge_iou: 0.2, refined_weight: 10.0, min_observations: 1, crop_box: None });
    for (c, s) in [([1.0, 0.0, 0.3], 0.9), ([1.01, 0.0, 0.3], 0.5)] {
        nms.update(&[det(c, 0.07, s)], 0);
        fusion.update(&[det(c, 0.07, s)], 0);
    }
    assert_eq!(nms.fruits[0].center, [1.0, 0.0, 0.3]);
    assert!((fusion.fruits[0].center[0] - (0.9 * 1.0 + 0.5 * 1.01) / 1.4).abs() < 1e-12);
    // Non-finite detections are counted and skipped.
    let u = nms.update(&[det([f64::NAN, 0.0, 0.0], 0.07, 0.9)], 1);
    assert_eq!((u.rejected, nms.len()), (1, 1));
    // Detections to base_link by the camera pose.
    let t = Isometry3::new(Vector3::new(0.1, 0.2, 0.3), Vector3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2));
    let d = ff3d::infer::Detection { class: 0, center: [1.0, 0.0, 0.0], size: [0.06, 0.08, 0.07], diameter: 0.07, score: 0.8, occlusion: 0.1, refined: false };
    let b = ff3d::mapping::to_base(&d, &t);
    assert!((b.center - Vector3::new(0.1, 1.2, 0.3)).norm() < 1e-12);
    assert!((b.size - Vector3::new(0.08, 0.06, 0.07)).norm() < 1e-12);
}

#[test]
fn overlapping_entries_of_one_fruit_merge_and_touching_apples_do_not() {
    use ff3d::mapping::world::{ScanReturns, World};
    let refine = ff3d::params::Params::default().refine.to_refine();
    for merge in [MergeMode::Nms, MergeMode::Fusion] {
        let mut world = World::new(MapParams { merge, merge_iou: 0.2, refined_weight: 10.0, min_observations: 1, crop_box: None }, Default::default(), 5.0, 0.01);
        let none = ScanReturns { xyz: &[], colour: None, origin: [0.0; 3] };
        // One scan boxes one apple twice, 2 cm apart (a map fruit takes one detection a scan).
        let seen = world.observe(&[det([1.0, 0.0, 0.3], 0.07, 0.8), det([1.02, 0.0, 0.3], 0.07, 0.6)], &none, &Vector3::zeros(), 0, &refine);
        assert_eq!((seen.map.added, seen.merged, world.map.len()), (2, 1, 1), "{merge:?}");
        let f = &world.map.fruits[0];
        // One scan, so one observation.
        assert_eq!((f.id, f.observations, f.score), (1, 1, 0.8));
        let expect = if merge == MergeMode::Nms { 1.0 } else { (0.8 * 1.0 + 0.6 * 1.02) / 1.4 };
        assert!((f.center[0] - expect).abs() < 1e-12, "{merge:?}: {}", f.center[0]);
        // A small box inside it in a later scan matches no fruit (IoU 0.08), and merges: a
        // second scan.
        let seen = world.observe(&[det([1.005, 0.0, 0.3], 0.03, 0.5)], &none, &Vector3::zeros(), 500_000_000, &refine);
        assert_eq!((seen.map.added, seen.merged, world.map.fruits[0].observations), (1, 1, 2), "{merge:?}");
        // Two touching 7 cm apples, each estimate 1.5 cm toward the other, stay two; so do
        // fruits of different classes at one place.
        let mut other = det([1.2, 0.3, 0.3], 0.07, 0.7);
        other.class = 1;
        let seen = world.observe(&[det([1.2, 0.015, 0.3], 0.07, 0.7), det([1.2, 0.055, 0.3], 0.07, 0.7), other], &none, &Vector3::zeros(), 1_000_000_000, &refine);
        assert_eq!(seen.merged, 0);
        assert_eq!(world.map.len(), 4);
        let mut twin = det([1.2, 0.3, 0.3], 0.07, 0.7);
        twin.class = 0;
        world.observe(&[twin], &none, &Vector3::zeros(), 2_000_000_000, &refine);
        assert_eq!(world.map.len(), 5);
        assert!(world.map.merge_overlapping().is_empty());
        // The planner sees every map fruit, by id.
        let ids: Vec<u32> = world.planner_fruits().iter().map(|f| f.id).collect();
        assert_eq!(ids, world.map.fruits.iter().map(|f| f.id).collect::<Vec<_>>());
    }
}

#[test]
fn a_fruit_is_reported_once_min_observations_scans_detected_it() {
    let mut map = FruitMap::new(MapParams { min_observations: 2, ..MapParams::default() });
    map.update(&[det([1.0, 0.0, 0.3], 0.07, 0.8), det([1.1, -0.2, 0.4], 0.07, 0.3)], 0);
    assert_eq!((map.len(), map.confirmed().count()), (2, 0), "one scan: two candidates");
    map.update(&[det([1.002, 0.0, 0.3], 0.07, 0.8)], 1);
    let confirmed: Vec<u32> = map.confirmed().map(|f| f.id).collect();
    assert_eq!((map.len(), confirmed), (2, vec![1]), "the fruit seen twice is reported, the other stays a candidate");
    // The same scan twice (a message delivered twice) is one observation: the candidate stays one.
    map.update(&[det([1.1, -0.2, 0.4], 0.07, 0.3)], 0);
    assert_eq!(map.fruits[1].observations, 1, "{:?}", map.fruits[1]);
    assert_eq!(map.confirmed().count(), 1);
}

#[test]
fn a_reported_fruit_keeps_its_id_when_it_merges_into_an_older_candidate() {
    let mut map = FruitMap::new(MapParams { min_observations: 2, ..MapParams::default() });
    // A small box first (a candidate, id 1), then the apple's full box twice: too little
    // overlap to match the small one (IoU 0.08), so a second entry, id 2, reported.
    map.update(&[det([1.005, 0.0, 0.3], 0.03, 0.5)], 0);
    map.update(&[det([1.0, 0.0, 0.3], 0.07, 0.8)], 1);
    map.update(&[det([1.0, 0.0, 0.3], 0.07, 0.8)], 2);
    assert_eq!(map.confirmed().map(|f| f.id).collect::<Vec<_>>(), [2]);
    // The two entries are one fruit: merged, it is still fruit 2 (the id the node published),
    // with the three scans' observations.
    assert_eq!(map.merge_overlapping(), [(2, 1)]);
    assert_eq!((map.len(), map.fruits[0].id, map.fruits[0].observations), (1, 2, 3));
    // Two candidates, or two reported fruits, keep the older id, as before.
    let mut map = FruitMap::new(MapParams { min_observations: 1, ..MapParams::default() });
    map.update(&[det([1.005, 0.0, 0.3], 0.03, 0.5)], 0);
    map.update(&[det([1.0, 0.0, 0.3], 0.07, 0.8)], 1);
    assert_eq!(map.merge_overlapping(), [(1, 2)]);
}

#[test]
fn detections_scored_zero_fuse_to_a_finite_estimate() {
    // The detector keeps scores above its threshold, but the map takes any finite one.
    let mut map = FruitMap::new(MapParams { merge: MergeMode::Fusion, min_observations: 1, ..MapParams::default() });
    map.update(&[det([1.0, 0.0, 0.3], 0.07, 0.0)], 0);
    map.update(&[det([1.01, 0.0, 0.3], 0.07, 0.0)], 1);
    let f = &map.fruits[0];
    assert!(map.len() == 1 && f.center.iter().chain(&f.detected_center).all(|v| v.is_finite()), "{f:?}");
    assert!((f.detected_center[0] - 1.005).abs() < 1e-12, "equal weights: the midpoint, {:?}", f.detected_center);
}

#[test]
fn detections_outside_the_crop_box_are_counted_and_not_mapped() {
    let mut params = ff3d::params::Params::default();
    // A box over the tree, its floor 10 cm above the soil at z = -0.75.
    params.apply_overrides(&["map.crop_box_m:=[0.2, -1.0, -0.65, 2.0, 1.0, 1.5]"]).unwrap();
    let mut map = FruitMap::new(params.map.to_map().unwrap());
    let on_soil = det([1.7, 0.7, -0.79], 0.1, 0.9);
    let behind = det([2.3, 0.0, 0.3], 0.07, 0.8);
    let on_floor = det([1.0, 0.0, -0.65], 0.07, 0.5);
    let u = map.update(&[on_soil, det([1.0, 0.0, 0.3], 0.07, 0.6), behind, on_floor], 0);
    assert_eq!((u.outside_crop_box, u.added, map.len()), (2, 2, 2), "the soil's and the far row's not mapped; the one on the box's floor is");
    assert!(map.fruits.iter().all(|f| f.center[2] >= -0.65 && f.center[0] <= 2.0));
    // No box (the default): everything is mapped.
    let mut all = FruitMap::new(MapParams::default());
    let u = all.update(&[det([1.7, 0.7, -0.79], 0.1, 0.9), det([2.3, 0.0, 0.3], 0.07, 0.8)], 0);
    assert_eq!((u.outside_crop_box, all.len()), (0, 2));
    // A box that is not six ordered finite numbers is refused, naming the parameter.
    for bad in ["[0.0, 0.0, 0.0]", "[1.0, -1.0, -1.0, 0.5, 1.0, 1.0]", "[0.0, 0.0, 0.0, 1e999, 1.0, 1.0]"] {
        let mut p = ff3d::params::Params::default();
        p.apply_overrides(&[format!("map.crop_box_m:={bad}")]).unwrap();
        let e = p.map.to_map().unwrap_err().to_string();
        assert!(e.contains("map.crop_box_m"), "{bad}: {e}");
    }
}

#[test]
fn the_novelty_weight_and_its_gradient_match_the_angles_and_finite_differences() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(29);
    let centre = Vector3::new(1.0, 0.1, 0.3);
    for _ in 0..60 {
        let seen: Vec<Vector3<f64>> = (0..rng.random_range(0..4)).map(|_| centre + Vector3::new(rng.random_range(-1.0..-0.5), rng.random_range(-0.6..0.6), rng.random_range(-0.4..0.4))).collect();
        let p = centre + Vector3::new(rng.random_range(-1.0..-0.3), rng.random_range(-0.7..0.7), rng.random_range(-0.5..0.5));
        let weight = rng.random_range(0.0..1.0);
        let (w, grad) = novelty_weight(&p, &centre, &seen, weight);
        // Independently: the angles at the fruit by acos, each view's factor (1 - cos)/2.
        let product: f64 = seen.iter().map(|s| (1.0 - ((p - centre).angle(&(s - centre))).cos()) / 2.0).product();
        assert!((w - (1.0 - weight + weight * product)).abs() < 1e-12);
        assert!((1.0 - weight - 1e-12..=1.0 + 1e-12).contains(&w));
        let h = 1e-6;
        let numeric = central_difference(|x| novelty_weight(x, &centre, &seen, weight).0, &p, h);
        assert!((grad - numeric).norm() <= 1e-6 * numeric.norm().max(1.0), "analytic {grad:?}, numeric {numeric:?}");
    }
    // Seen from the candidate's own direction: no novelty; from the opposite side: full.
    let s = centre + Vector3::new(-0.8, 0.0, 0.0);
    assert!(novelty_weight(&(centre + Vector3::new(-0.5, 0.0, 0.0)), &centre, &[s], 1.0).0.abs() < 1e-12);
    assert!((novelty_weight(&(centre + Vector3::new(0.5, 0.0, 0.0)), &centre, &[s], 1.0).0 - 1.0).abs() < 1e-12);
}

#[test]
fn the_information_gain_with_novelty_has_its_analytic_gradient() {
    let (gaussians, fruits) = canopy(11, 400);
    let field = OcclusionField::new(gaussians, 5.0);
    let targets: Vec<FruitTarget> = fruits.iter().map(|f| f.target).collect();
    let mut rng = rand::rngs::StdRng::seed_from_u64(12);
    let novelty = Novelty { weight: 0.7, seen_from: targets.iter().map(|_| (0..2).map(|_| Vector3::new(0.2, rng.random_range(-0.3..0.3), rng.random_range(0.2..0.5))).collect()).collect() };
    // With the frame term too, so each of the three factors' product rule is checked.
    let (_, fov) = sim_camera();
    let look = targets.iter().map(|t| t.center).sum::<Vector3<f64>>() / targets.len() as f64;
    let framing = Framing { term: FrameTerm { fov, edge: 0.9 }, look_at: look };
    let mut tested = 0;
    for (model, framing) in [(VisibilityModel::Paper, None), (VisibilityModel::BeerLambert { extinction_per_m: 100.0 }, None), (VisibilityModel::BeerLambert { extinction_per_m: 100.0 }, Some(&framing))] {
        for _ in 0..30 {
            let p = Vector3::new(rng.random_range(0.2..0.5), rng.random_range(-0.4..0.4), rng.random_range(0.1..0.6));
            let (ig, grad) = information_gain(&field, &model, &targets, &p, framing, Some(&novelty));
            let (plain, _) = information_gain(&field, &model, &targets, &p, framing, None);
            assert!(ig <= plain + 1e-12, "the weights are at most 1");
            let h = 1e-5;
            let numeric = central_difference(|x| information_gain(&field, &model, &targets, x, framing, Some(&novelty)).0, &p, h);
            if numeric.norm() > 1e-3 {
                tested += 1;
                assert!((grad - numeric).norm() <= 1e-4 * numeric.norm() + 1e-7, "at {p:?}: analytic {grad:?}, numeric {numeric:?}");
            }
        }
    }
    assert!(tested >= 75, "only {tested} positions with a gradient");
}

#[test]
fn with_novelty_the_planner_looks_from_a_new_direction_within_the_constraints() {
    let robot = robot();
    let (camera, joints) = initial_camera();
    let (mut angle_paper, mut angle_novel) = (0.0, 0.0);
    for seed in 1..=4 {
        let (gaussians, mut fruits) = canopy(seed, 600);
        // Every fruit was detected from the current camera.
        for f in &mut fruits {
            f.seen_from = vec![camera.translation.vector];
        }
        let field = OcclusionField::new(gaussians, 5.0);
        let base = NbvParams { min_target_distance_m: 0.6, view_distance_m: 0.7, ..Default::default() };
        let novel_params = NbvParams { view_novelty: 1.0, ..base.clone() };
        let (paper, novel) = (plan(&field, &fruits, &camera, &joints, &robot, &base), plan(&field, &fruits, &camera, &joints, &robot, &novel_params));
        for (r, params) in [(&paper, &base), (&novel, &novel_params)] {
            assert_eq!(r.status, NbvStatus::Optimised, "seed {seed}");
            let all: Vec<FruitTarget> = fruits.iter().map(|f| f.target).collect();
            let targets: Vec<FruitTarget> = r.targets.iter().map(|i| fruits[*i].target).collect();
            let centroid = targets.iter().map(|t| t.center).sum::<Vector3<f64>>() / targets.len() as f64;
            let p = r.camera_pose.translation.vector;
            assert_eq!(Constraints::new(params, &field, &all, Some(centroid)).violation(&p), None, "seed {seed}");
            let held = ur5::forward(&r.joints) * robot.t_tool0_camera;
            assert!((held.translation.vector - p).norm() < 1e-7);
        }
        // The mean angle at the targets between the earlier view and the planned one.
        let angle = |r: &ff3d::nbv::planner::NbvResult| r.targets.iter().map(|i| (r.camera_pose.translation.vector - fruits[*i].target.center).angle(&(camera.translation.vector - fruits[*i].target.center))).sum::<f64>() / r.targets.len() as f64;
        angle_paper += angle(&paper) / 4.0;
        angle_novel += angle(&novel) / 4.0;
    }
    assert!(angle_novel > angle_paper + 10f64.to_radians(), "mean angle from the earlier view: novelty {:.1} deg, paper {:.1} deg", angle_novel.to_degrees(), angle_paper.to_degrees());
}

#[test]
fn the_planner_samples_the_narrow_cap_densely_from_a_feasible_camera_too() {
    // The same geometry with the camera already in the cap (session 29: a view far to one side
    // found no feasible sparse start, and the current camera alone could not look at the new
    // targets, so the plan fell back to the current pose).
    let robot = robot();
    let params = NbvParams::default();
    let (field, fruits, all, centroid) = narrow_cap_scene(params.cull_sigma);
    let cons = Constraints::new(&params, &field, &all, Some(centroid));
    let sparse = ff3d::nbv::planner::sphere_directions(params.starts as usize * 4);
    assert!(sparse.iter().all(|d| cons.violation(&(centroid + d * params.view_distance_m)).is_some()));
    let dense = ff3d::nbv::planner::sphere_directions(params.starts as usize * 64);
    let (camera, joints) = dense
        .iter()
        .map(|d| centroid + d * params.view_distance_m)
        .filter(|p| cons.violation(p).is_none())
        .find_map(|p| match ff3d::nbv::planner::reachable_pose(&p, &(centroid + Vector3::new(0.0, 0.3, 0.0)), &robot, &ur5::HOME) {
            (pose, Some(q)) => Some((pose, q)),
            _ => None,
        })
        .expect("a camera in the cap, looking beside the targets");
    assert_eq!(cons.violation(&camera.translation.vector), None);
    let r = plan(&field, &fruits, &camera, &joints, &robot, &params);
    assert_eq!(r.status, NbvStatus::Optimised);
    assert!(r.starts > 1, "only the current camera was tried");
    assert_eq!(cons.violation(&r.camera_pose.translation.vector), None);
    let held = ur5::forward(&r.joints) * robot.t_tool0_camera;
    assert!((held.translation.vector - r.camera_pose.translation.vector).norm() < 1e-7);
}

#[test]
fn the_world_keeps_each_fruits_distinct_views_for_the_planner() {
    use ff3d::mapping::world::{ScanReturns, World};
    let refine = ff3d::params::Params::default().refine.to_refine();
    let mut world = World::new(MapParams::default(), Default::default(), 5.0, 0.01);
    let none = ScanReturns { xyz: &[], colour: None, origin: [0.0; 3] };
    let camera = |k: usize| Vector3::new(0.3, -0.4 + 0.1 * k as f64, 0.35);
    // Five scans from one pose (2 mm of jitter) are one view.
    for s in 0..5 {
        world.observe(&[det([1.0, 0.0, 0.3], 0.07, 0.8)], &none, &(camera(0) + Vector3::new(0.002 * s as f64, 0.0, 0.0)), s as u64, &refine);
    }
    assert_eq!(world.planner_fruits()[0].seen_from, vec![camera(0)]);
    // A scan that did not detect it adds no view of it.
    world.observe(&[det([1.1, 0.3, 0.3], 0.07, 0.8)], &none, &camera(1), 5, &refine);
    let fruits = world.planner_fruits();
    assert_eq!((fruits[0].seen_from.len(), fruits[1].seen_from.clone()), (1, vec![camera(1)]));
    // Twenty distinct views: the latest sixteen are kept, oldest first.
    for k in 2..22 {
        world.observe(&[det([1.0, 0.0, 0.3], 0.07, 0.8)], &none, &camera(k), 4 + k as u64, &refine);
    }
    let kept = &world.planner_fruits()[0].seen_from;
    assert_eq!(kept.len(), 16);
    assert_eq!((kept[0], kept[15]), (camera(6), camera(21)));
}

#[test]
fn returns_beyond_obstacles_max_range_grow_no_obstacle_and_are_counted() {
    // A leaf patch 0.8 m from the Lidar and the ground 6 m away, each a voxel's worth of
    // points: with a 3 m range only the patch becomes a Gaussian; with none both do.
    use ff3d::mapping::world::{ScanReturns, World};
    let refine = ff3d::params::Params::default().refine.to_refine();
    let patch = |c: [f32; 3]| (0..40).map(move |i| [c[0] + 0.001 * (i % 7) as f32, c[1] + 0.002 * (i % 5) as f32, c[2] + 0.0015 * (i % 3) as f32]);
    let xyz: Vec<[f32; 3]> = patch([0.8, 0.01, 0.01]).chain(patch([6.0, 0.01, -0.75])).collect();
    let returns = ScanReturns { xyz: &xyz, colour: None, origin: [0.0; 3] };
    let mut gaussians = Vec::new();
    for range in [None, Some(3.0)] {
        let mut world = World::new(MapParams::default(), Default::default(), 5.0, 0.01).with_obstacle_range(range);
        let seen = world.observe(&[], &returns, &Vector3::zeros(), 1, &refine);
        gaussians.push((world.obstacles.len(), seen.beyond_obstacle_range));
    }
    assert_eq!(gaussians, [(2, 0), (1, 40)]);
    let mut p = ff3d::params::Params::default();
    p.set("obstacles.max_range_m", &ff3d::params::ParamValue::Double(-1.0)).unwrap();
    assert!(p.validate().unwrap_err().to_string().contains("obstacles.max_range_m"));
}

#[test]
fn with_current_view_in_frame_a_fruit_outside_the_image_is_not_seen_by_the_current_view() {
    // Two fruits no view has seen, nothing in front of either: one in front of the camera
    // inside its image, one behind it. The current view's clear line takes both out of the
    // under-observed set by default; with `current_view_in_frame` only the one in its image.
    let (_, fov) = sim_camera();
    let robot = Robot { fov: Some(fov), ..robot() };
    let joints = ur5::HOME;
    let camera = ur5::forward(&joints) * robot.t_tool0_camera;
    let in_camera = |p: Vector3<f64>| (camera * nalgebra::Point3::from(p)).coords;
    let fruits = vec![unseen_fruit(0, in_camera(Vector3::new(0.0, 0.0, 1.0))), unseen_fruit(1, in_camera(Vector3::new(0.0, 0.0, -0.6)))];
    let field = OcclusionField::new(Vec::new(), 3.5);
    let mut params = NbvParams::default();
    assert!(!params.current_view_in_frame);
    let r = plan(&field, &fruits, &camera, &joints, &robot, &params);
    assert_eq!((r.status, r.under_observed.len()), (NbvStatus::NothingToObserve, 0));
    params.current_view_in_frame = true;
    assert_eq!(plan(&field, &fruits, &camera, &joints, &robot, &params).under_observed, vec![1]);
}
