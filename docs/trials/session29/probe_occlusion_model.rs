//! Session 29 (not in the suite: it prints): does the planner's occlusion model point to the
//! views that see an apple? Scenes 7000-7014 (9 apples; the first three heavily occluded).
//! The obstacle Gaussians are grown as the trial grows them from the initial view's five
//! scans, the points within 1 cm of an apple's true sphere left out. For each apple, over
//! the eyes of `probe_oracle_view.rs` (spheres around the apple, reachable, camera height
//! 0.05-0.9 m), the true visible share (ray casts through its disc) against what the model
//! predicts: the un-normalised occlusion on the ray to the apple's centre (the planner's), and
//! the mean Beer-Lambert visibility exp(-k I) over seven rays through the disc (k 100 /m).
//! Per apple: the rank correlation, and the true share at each model's best eye 1 m away
//! against the best share there (`PROBE_DIST` sets the distance the picks are made at: 1.0
//! by default, 0.6 for `probe_logs/occlusion_model_angle_06m.log`). The `WEIGHTS` rows score
//! an eye by the angle away from the initial view's direction to the apple (1 - cos) blended
//! with the obstacles' occlusion: −cos − I / w (w = 0: the occlusion alone, 1e9: the angle
//! alone). `probe_logs/occlusion_model_unknown_space.log` is the first version, where the rows
//! scored −(I + w · I_unknown) with w 0, 0.1, 0.3, 1, 3, I_unknown the occlusion by the
//! unknown space (the `unknown` field below, now unused). Copy into `tests/`, then
//! `cargo test --release --test probe_occlusion_model -- --ignored --nocapture`.
use ff3d::nbv::occlusion::{FruitTarget, OcclusionField};
use ff3d::sim::world::Kind;
use nalgebra::{Point3, Vector3};
use std::collections::HashSet;

fn visible_share(session: &ff3d::sim::scenario::Session, apple: usize, eye: Point3<f64>) -> f64 {
    let a = &session.scene.apples[apple];
    let prim = session.scene.world.primitives.iter().position(|p| matches!(p.kind, Kind::Apple(i) if i as usize == apple)).unwrap() as u32;
    let axis = (a.centre - eye).normalize();
    let u = axis.cross(&Vector3::z()).normalize();
    let v = axis.cross(&u);
    let mut seen = 0;
    for k in 0..300 {
        let rr = a.radius * 0.97 * ((k as f64 + 0.5) / 300.0).sqrt();
        let th = k as f64 * 2.399963;
        let p = a.centre + u * (rr * th.cos()) + v * (rr * th.sin());
        if let Some(h) = session.scene.world.cast(eye.cast(), (p - eye).normalize().cast(), 5.0) {
            seen += (h.primitive == Some(prim)) as usize;
        }
    }
    seen as f64 / 300.0
}

/// The unknown-space voxel (m) and how far behind a return its shadow reaches (m).
fn voxel() -> f64 {
    0.04
}
const SHADOW_DEPTH_M: f64 = 0.4;
/// Weights of the unknown space's occlusion against the obstacles'.
const WEIGHTS: [f64; 5] = [0.0, 0.01, 0.1, 1.0, 1e9];

fn ranks(x: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..x.len()).collect();
    idx.sort_by(|a, b| x[*a].total_cmp(&x[*b]));
    let mut r = vec![0.0; x.len()];
    for (k, i) in idx.into_iter().enumerate() {
        r[i] = k as f64;
    }
    r
}

fn spearman(a: &[f64], b: &[f64]) -> f64 {
    let (ra, rb) = (ranks(a), ranks(b));
    let n = a.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = rb.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt().max(1e-12)
}

#[test]
#[ignore]
fn probe_occlusion_model() {
    let params = ff3d::params::Params::default();
    let config = ff3d::sim::scenario::SimConfig::default();
    let (margin, k) = (params.obstacles.fruit_margin_m, 100.0);
    let mut summary: Vec<(bool, f64, f64, f64, f64, f64, f64)> = Vec::new();
    let mut unknown_rows: Vec<(bool, Vec<f64>, Vec<f64>)> = Vec::new();
    for seed in 7000u64..7015 {
        let session = ff3d::sim::scenario::Session::new(&config, seed).unwrap();
        let initial_eye = session.scan_path(1)[0].translation.vector;
        let joints = session.reach(&session.scan_path(1)[0], &ff3d::nbv::ur5::HOME).unwrap();
        let mut obstacles = ff3d::nbv::gaussian::ObstacleMap::new(params.obstacles.to_obstacles());
        let vox = voxel();
        let key = |p: &Vector3<f64>| [(p.x / vox).floor() as i32, (p.y / vox).floor() as i32, (p.z / vox).floor() as i32];
        let (mut free, mut occupied, mut shadow) = (HashSet::new(), HashSet::new(), HashSet::new());
        for scan in 0..5 {
            let view = session.simulate_view(scan, joints).unwrap();
            let t_base_lidar = view.t_base_camera * session.t_camera_lidar_published;
            let all: Vec<Vector3<f64>> = ff3d::sensor::colorize::transform_points(&view.lidar.points, &t_base_lidar).iter().map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect();
            let o = t_base_lidar.translation.vector;
            for p in &all {
                let d = p - o;
                let len = d.norm();
                let u = d / len;
                occupied.insert(key(p));
                let mut t = 0.3;
                while t < len - vox {
                    free.insert(key(&(o + u * t)));
                    t += 0.5 * vox;
                }
                let mut t = len + vox;
                while t < len + SHADOW_DEPTH_M {
                    shadow.insert(key(&(o + u * t)));
                    t += 0.5 * vox;
                }
            }
            let pts: Vec<Vector3<f64>> = all
                .into_iter()
                .filter(|p| session.scene.apples.iter().all(|a| (p - a.centre.coords).norm() > a.radius + margin))
                .collect();
            obstacles.add_points(&pts);
        }
        let field = OcclusionField::new(obstacles.gaussians(), params.nbv.cull_sigma);
        // Unknown space: shadowed by some return, never passed through, holding no return, and
        // not inside an apple (its own far side is shadowed).
        let unknown: Vec<ff3d::nbv::gaussian::Gaussian> = shadow
            .iter()
            .filter(|k| !free.contains(*k) && !occupied.contains(*k))
            .map(|k| Vector3::new((k[0] as f64 + 0.5) * vox, (k[1] as f64 + 0.5) * vox, (k[2] as f64 + 0.5) * vox))
            .filter(|c| c.z > -0.7 && session.scene.apples.iter().all(|a| (c - a.centre.coords).norm() > a.radius + 0.5 * vox))
            .map(|c| ff3d::nbv::gaussian::Gaussian::from_rotation_scales(c, nalgebra::UnitQuaternion::identity(), Vector3::repeat(0.5 * vox)).unwrap())
            .collect();
        let unknown_count = unknown.len();
        let unknown = OcclusionField::new(unknown, params.nbv.cull_sigma);
        eprintln!("seed {seed}: {} obstacle Gaussians, {unknown_count} unknown voxels", field.len());
        for (i, a) in session.scene.apples.iter().enumerate() {
            let axis_offsets: Vec<(f64, f64)> = std::iter::once((0.0, 0.0)).chain((0..6).map(|j| (0.7, j as f64 * std::f64::consts::PI / 3.0))).collect();
            let (mut truth, mut centre_raw, mut disc_vis, mut far) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
            let mut with_unknown: Vec<Vec<f64>> = vec![Vec::new(); WEIGHTS.len()];
            for az in (-8..=8).map(|k| (k as f64 * 10.0).to_radians()) {
                for el in (-4..=7).map(|k| (k as f64 * 10.0).to_radians()) {
                    for dist in [0.6, 0.8, 1.0] {
                        let eye = a.centre + Vector3::new(-az.cos() * el.cos(), az.sin() * el.cos(), el.sin()) * dist;
                        if eye.z < 0.05 || eye.z > 0.9 || session.reach(&ff3d::geometry::look_at(eye, a.centre), &ff3d::nbv::ur5::HOME).is_none() {
                            continue;
                        }
                        let axis = (a.centre - eye).normalize();
                        let u = axis.cross(&Vector3::z()).normalize();
                        let v = axis.cross(&u);
                        let cam = eye.coords;
                        truth.push(visible_share(&session, i, eye));
                        let target = FruitTarget { center: a.centre.coords, radius: a.radius };
                        let known = field.raw_occlusion(&cam, &target);
                        let unseen = unknown.raw_occlusion(&cam, &target);
                        let _ = unseen;
                        // The angle away from the initial view's direction to the apple, blended with the obstacles' occlusion.
                        let cos_initial = (eye - a.centre).normalize().dot(&(initial_eye - a.centre.coords).normalize());
                        for (w, col) in WEIGHTS.iter().zip(with_unknown.iter_mut()) {
                            col.push(if *w == 0.0 { -known } else { -cos_initial - known / w });
                        }
                        centre_raw.push(known);
                        let vis: f64 = axis_offsets
                            .iter()
                            .map(|(rho, th)| {
                                // The near surface point on the ray through this point of the disc.
                                let off = (u * th.cos() + v * th.sin()) * (rho * a.radius);
                                let surface = a.centre.coords + off - axis * (a.radius * (1.0 - rho * rho).sqrt());
                                (-k * field.raw_occlusion(&cam, &FruitTarget { center: surface, radius: 0.0 })).exp()
                            })
                            .sum::<f64>()
                            / axis_offsets.len() as f64;
                        disc_vis.push(vis);
                        far.push((dist - std::env::var("PROBE_DIST").ok().and_then(|v| v.parse::<f64>().ok()).unwrap_or(1.0)).abs() < 1e-9);
                    }
                }
            }
            if truth.is_empty() {
                continue;
            }
            let neg_raw: Vec<f64> = centre_raw.iter().map(|x| -x).collect();
            let (rho_centre, rho_disc) = (spearman(&neg_raw, &truth), spearman(&disc_vis, &truth));
            let at_best = |score: &[f64]| -> f64 {
                let best = (0..truth.len()).filter(|j| far[*j]).max_by(|x, y| score[*x].total_cmp(&score[*y]));
                best.map_or(f64::NAN, |j| truth[j])
            };
            let oracle = (0..truth.len()).filter(|j| far[*j]).map(|j| truth[j]).fold(0.0, f64::max);
            let (t_centre, t_disc) = (at_best(&neg_raw), at_best(&disc_vis));
            let mean_truth_far = (0..truth.len()).filter(|j| far[*j]).map(|j| truth[j]).sum::<f64>() / far.iter().filter(|f| **f).count().max(1) as f64;
            let picks: Vec<f64> = with_unknown.iter().map(|c| at_best(c)).collect();
            let corrs: Vec<f64> = with_unknown.iter().map(|c| spearman(c, &truth)).collect();
            eprintln!("seed {seed} apple {i} unknown weights {WEIGHTS:?}: rank corr {corrs:.2?} picks {picks:.2?}");
            unknown_rows.push((i < 3, corrs, picks));
            eprintln!("seed {seed} apple {i} heavy {:5} eyes {:3}: rank corr centre-ray {rho_centre:+.2} disc {rho_disc:+.2}; at 1 m: best {oracle:.2} mean {mean_truth_far:.2}, at the centre ray's best {t_centre:.2}, at the disc's best {t_disc:.2}", i < 3, truth.len());
            summary.push((i < 3, rho_centre, rho_disc, oracle, t_centre, t_disc, mean_truth_far));
        }
    }
    for heavy in [true, false] {
        let s: Vec<_> = summary.iter().filter(|r| r.0 == heavy && !r.4.is_nan()).collect();
        let n = s.len() as f64;
        let m = |f: &dyn Fn(&&(bool, f64, f64, f64, f64, f64, f64)) -> f64| s.iter().map(f).sum::<f64>() / n;
        let u: Vec<_> = unknown_rows.iter().filter(|r| r.0 == heavy && !r.2[0].is_nan()).collect();
        let col = |f: &dyn Fn(&(bool, Vec<f64>, Vec<f64>)) -> &Vec<f64>| -> Vec<f64> { (0..WEIGHTS.len()).map(|j| u.iter().map(|r| f(r)[j]).sum::<f64>() / u.len() as f64).collect() };
        eprintln!("SUMMARY heavy {heavy} unknown weights {WEIGHTS:?}: rank corr {:.2?} picks {:.2?}", col(&|r| &r.1), col(&|r| &r.2));
        eprintln!("SUMMARY heavy {heavy} n {n}: rank corr centre-ray {:.2} disc {:.2}; at 1 m: best {:.2}, mean {:.2}, centre ray's pick {:.2}, disc's pick {:.2}", m(&|r| r.1), m(&|r| r.2), m(&|r| r.3), m(&|r| r.6), m(&|r| r.4), m(&|r| r.5));
    }
}
