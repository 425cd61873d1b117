//! Session 30 (not in the suite: it prints): which model of the initial view's obstacle
//! returns points to the views that see an apple? Scenes 7000-7014, the initial pose's five
//! scans, the eyes of `docs/trials/session29/probe_oracle_view.rs`; per apple the rank
//! correlation of each model's visibility with the true visible share, and the true share at
//! each model's best eye at 0.6 m and 1.0 m. Models:
//! - `gauss`: the trial's obstacle Gaussians (points more than 1 cm outside the apple's true
//!   sphere), Beer-Lambert exp(-k I) averaged over seven rays through the disc (k 100 /m);
//! - `gauss_nofruit`: the same without the returns on any apple (labels: what a perfect
//!   colour test would drop; 2 cm range noise puts many apple returns outside the margin);
//! - `gauss_nofruit_2cm`: the same with 2 cm voxels (at least 3 points);
//! - `occupancy`: voxels of `VOXEL` m holding at least `MIN_POINTS` non-apple returns; the
//!   share of `RAYS` rays through the disc that reach the apple's surface (less one voxel)
//!   without entering one;
//! - `occ_unknown`, `occ_unknown_half`: the same, a voxel no ray crossed but in some return's
//!   shadow (up to `PROBE_SHADOW` m behind it, 0.3 by default) blocking (0) or passing half;
//! - `surfels`: one disc of `SURFEL_R` per `SURFEL_CELL` cell of non-apple returns, at their
//!   mean, facing the true surface normal (the sim's): thin leaves as thin as they are.
//! `PROBE_RANGE_NOISE` sets the Lidar's range noise (0.02 m by default; 0 for
//! `probe_logs/obstacle_models_noiseless.log`). Copy into `tests/`, then
//! `cargo test --release --test probe_obstacle_models -- --ignored --nocapture`.
use ff3d::nbv::occlusion::{FruitTarget, OcclusionField};
use ff3d::sim::world::Kind;
use nalgebra::{Point3, Vector3};
use std::collections::{HashMap, HashSet};

const VOXEL: f64 = 0.02;
const MIN_POINTS: usize = 2;
const RAYS: usize = 60;

fn disc(centre: Point3<f64>, radius: f64, eye: Point3<f64>, n: usize) -> Vec<Point3<f64>> {
    let axis = (centre - eye).normalize();
    let u = axis.cross(&Vector3::z()).normalize();
    let v = axis.cross(&u);
    (0..n)
        .map(|k| {
            let rr = radius * 0.97 * ((k as f64 + 0.5) / n as f64).sqrt();
            let th = k as f64 * 2.399963;
            centre + u * (rr * th.cos()) + v * (rr * th.sin())
        })
        .collect()
}

fn true_share(session: &ff3d::sim::scenario::Session, prim: u32, centre: Point3<f64>, radius: f64, eye: Point3<f64>) -> f64 {
    let pts = disc(centre, radius, eye, 200);
    pts.iter().filter(|p| session.scene.world.cast(eye.cast(), (*p - eye).normalize().cast(), 5.0).is_some_and(|h| h.primitive == Some(prim))).count() as f64 / pts.len() as f64
}

/// The near surface point of the sphere on the ray from `eye` through `p` (a disc point).
fn surface(centre: Point3<f64>, radius: f64, eye: Point3<f64>, p: Point3<f64>) -> Point3<f64> {
    let d = (p - eye).normalize();
    let oc = eye - centre;
    let b = oc.dot(&d);
    let c = oc.norm_squared() - radius * radius;
    let t = -b - (b * b - c).max(0.0).sqrt();
    eye + d * t
}

fn gauss_vis(field: &OcclusionField, centre: Point3<f64>, radius: f64, eye: Point3<f64>) -> f64 {
    let pts = disc(centre, radius, eye, 7);
    pts.iter().map(|p| (-100.0 * field.raw_occlusion(&eye.coords, &FruitTarget { center: surface(centre, radius, eye, *p).coords, radius: 0.0 })).exp()).sum::<f64>() / 7.0
}

fn occupancy_vis(occ: &HashSet<[i32; 3]>, centre: Point3<f64>, radius: f64, eye: Point3<f64>) -> f64 {
    let key = |p: &Point3<f64>| [(p.x / VOXEL).floor() as i32, (p.y / VOXEL).floor() as i32, (p.z / VOXEL).floor() as i32];
    let pts = disc(centre, radius, eye, RAYS);
    let clear = pts
        .iter()
        .filter(|p| {
            let s = surface(centre, radius, eye, **p);
            let len = (s - eye).norm() - VOXEL;
            let d = (s - eye) / (s - eye).norm();
            let mut t = 0.15;
            while t < len {
                if occ.contains(&key(&(eye + d * t))) {
                    return false;
                }
                t += 0.4 * VOXEL;
            }
            true
        })
        .count();
    clear as f64 / RAYS as f64
}

/// Transmission along the disc rays when a voxel that is neither occupied nor ever crossed by a
/// Lidar ray but lies in some return's shadow passes `unknown_pass` of the light.
fn unknown_vis(occ: &HashSet<[i32; 3]>, free: &HashSet<[i32; 3]>, shadow: &HashSet<[i32; 3]>, unknown_pass: f64, centre: Point3<f64>, radius: f64, eye: Point3<f64>) -> f64 {
    let key = |p: &Point3<f64>| [(p.x / VOXEL).floor() as i32, (p.y / VOXEL).floor() as i32, (p.z / VOXEL).floor() as i32];
    let pts = disc(centre, radius, eye, RAYS);
    pts.iter()
        .map(|p| {
            let s = surface(centre, radius, eye, *p);
            let len = (s - eye).norm() - VOXEL;
            let d = (s - eye) / (s - eye).norm();
            let (mut t, mut pass, mut last) = (0.15, 1.0, [i32::MAX; 3]);
            while t < len {
                let k = key(&(eye + d * t));
                if k != last {
                    if occ.contains(&k) {
                        return 0.0;
                    }
                    if !free.contains(&k) && shadow.contains(&k) {
                        pass *= unknown_pass;
                    }
                    last = k;
                }
                t += 0.4 * VOXEL;
            }
            pass
        })
        .sum::<f64>()
        / RAYS as f64
}

fn surfel_vis(index: &HashMap<[i32; 3], Vec<(Vector3<f64>, Vector3<f64>)>>, centre: Point3<f64>, radius: f64, eye: Point3<f64>) -> f64 {
    let key = |p: &Point3<f64>| [(p.x / SURFEL_INDEX).floor() as i32, (p.y / SURFEL_INDEX).floor() as i32, (p.z / SURFEL_INDEX).floor() as i32];
    let pts = disc(centre, radius, eye, RAYS);
    let clear = pts
        .iter()
        .filter(|p| {
            let s = surface(centre, radius, eye, **p);
            let len = (s - eye).norm() - 0.005;
            let d = (s - eye) / (s - eye).norm();
            let (mut t, mut last) = (0.15, [i32::MAX; 3]);
            while t < len {
                let k = key(&(eye + d * t));
                if k != last {
                    last = k;
                    if let Some(list) = index.get(&k) {
                        for (c, n) in list {
                            let dn = d.dot(n);
                            if dn.abs() < 1e-6 {
                                continue;
                            }
                            let tt = (c - eye.coords).dot(n) / dn;
                            if tt > 0.15 && tt < len && ((eye.coords + d * tt) - c).norm() < SURFEL_R {
                                return false;
                            }
                        }
                    }
                }
                t += 0.3 * SURFEL_INDEX;
            }
            true
        })
        .count();
    clear as f64 / RAYS as f64
}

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

const MODELS: [&str; 7] = ["gauss", "gauss_nofruit", "gauss_nofruit_2cm", "occupancy", "occ_unknown", "occ_unknown_half", "surfels"];
/// Surfels: one per `SURFEL_CELL` cell of non-apple returns (their mean, the true surface normal there), discs of `SURFEL_R`.
const SURFEL_CELL: f64 = 0.005;
const SURFEL_R: f64 = 0.004;
const SURFEL_INDEX: f64 = 0.01;

#[test]
#[ignore]
fn probe_obstacle_models() {
    let params = ff3d::params::Params::default();
    let mut config = ff3d::sim::scenario::SimConfig::default();
    if let Some(v) = std::env::var("PROBE_RANGE_NOISE").ok().and_then(|v| v.parse().ok()) {
        config.lidar.range_noise_m = v;
    }
    let margin = params.obstacles.fruit_margin_m;
    // Per apple: heavy, [per model: rank corr, pick 0.6, pick 1.0], best 0.6, best 1.0, mean 0.6, mean 1.0.
    let mut rows: Vec<(bool, Vec<[f64; 3]>, [f64; 4])> = Vec::new();
    for seed in 7000u64..7015 {
        let session = ff3d::sim::scenario::Session::new(&config, seed).unwrap();
        let joints = session.reach(&session.scan_path(1)[0], &ff3d::nbv::ur5::HOME).unwrap();
        let apple_prims: HashSet<u32> = session.scene.world.primitives.iter().enumerate().filter(|(_, p)| matches!(p.kind, Kind::Apple(_))).map(|(k, _)| k as u32).collect();
        let mut all_obstacles = ff3d::nbv::gaussian::ObstacleMap::new(params.obstacles.to_obstacles());
        let mut nofruit = ff3d::nbv::gaussian::ObstacleMap::new(params.obstacles.to_obstacles());
        let mut fine_params = params.obstacles.to_obstacles();
        fine_params.voxel_size = 0.02;
        fine_params.min_points = 3;
        let mut nofruit_fine = ff3d::nbv::gaussian::ObstacleMap::new(fine_params);
        let mut counts: HashMap<[i32; 3], usize> = HashMap::new();
        let (mut free, mut shadow) = (HashSet::new(), HashSet::new());
        let mut cells: HashMap<[i32; 3], (Vector3<f64>, Vector3<f64>, usize)> = HashMap::new();
        let vkey = |p: &Vector3<f64>| [(p.x / VOXEL).floor() as i32, (p.y / VOXEL).floor() as i32, (p.z / VOXEL).floor() as i32];
        for scan in 0..5 {
            let view = session.simulate_view(scan, joints).unwrap();
            let t_base_lidar = view.t_base_camera * session.t_camera_lidar_published;
            let pts = ff3d::sensor::colorize::transform_points(&view.lidar.points, &t_base_lidar);
            let (mut a, mut b) = (Vec::new(), Vec::new());
            let o = t_base_lidar.translation.vector;
            for (p, prim) in pts.iter().zip(&view.lidar.primitive) {
                let p = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                let (len, u) = ((p - o).norm(), (p - o).normalize());
                let mut t = 0.3;
                while t < len - VOXEL {
                    free.insert(vkey(&(o + u * t)));
                    t += 0.5 * VOXEL;
                }
                let mut t = len + VOXEL;
                while t < len + std::env::var("PROBE_SHADOW").ok().and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.3) {
                    shadow.insert(vkey(&(o + u * t)));
                    t += 0.5 * VOXEL;
                }
                if session.scene.apples.iter().all(|ap| (p - ap.centre.coords).norm() > ap.radius + margin) {
                    a.push(p);
                }
                if !prim.is_some_and(|k| apple_prims.contains(&k)) {
                    b.push(p);
                    if let Some(h) = session.scene.world.cast(Point3::from(o).cast(), (p - o).normalize().cast(), 9.0) {
                        let c = cells.entry([(p.x / SURFEL_CELL).floor() as i32, (p.y / SURFEL_CELL).floor() as i32, (p.z / SURFEL_CELL).floor() as i32]).or_insert((Vector3::zeros(), Vector3::zeros(), 0));
                        c.0 += p;
                        c.1 = h.normal.cast();
                        c.2 += 1;
                    }
                    *counts.entry([(p.x / VOXEL).floor() as i32, (p.y / VOXEL).floor() as i32, (p.z / VOXEL).floor() as i32]).or_default() += 1;
                }
            }
            all_obstacles.add_points(&a);
            nofruit.add_points(&b);
            nofruit_fine.add_points(&b);
        }
        let fields = [all_obstacles.gaussians(), nofruit.gaussians(), nofruit_fine.gaussians()].map(|g| OcclusionField::new(g, params.nbv.cull_sigma));
        let mut index: HashMap<[i32; 3], Vec<(Vector3<f64>, Vector3<f64>)>> = HashMap::new();
        for (c, n, k) in cells.values() {
            let c = c / *k as f64;
            let lo = (c - Vector3::repeat(SURFEL_R)) / SURFEL_INDEX;
            let hi = (c + Vector3::repeat(SURFEL_R)) / SURFEL_INDEX;
            for x in lo.x.floor() as i32..=hi.x.floor() as i32 {
                for y in lo.y.floor() as i32..=hi.y.floor() as i32 {
                    for z in lo.z.floor() as i32..=hi.z.floor() as i32 {
                        index.entry([x, y, z]).or_default().push((c, *n));
                    }
                }
            }
        }
        let occ: HashSet<[i32; 3]> = counts.into_iter().filter(|(_, n)| *n >= MIN_POINTS).map(|(k, _)| k).collect();
        eprintln!("seed {seed}: Gaussians {} / {} / {}, occupied voxels {}", fields[0].len(), fields[1].len(), fields[2].len(), occ.len());
        for (i, a) in session.scene.apples.iter().enumerate() {
            let prim = session.scene.world.primitives.iter().position(|p| matches!(p.kind, Kind::Apple(j) if j as usize == i)).unwrap() as u32;
            let (mut truth, mut dist) = (Vec::new(), Vec::new());
            let mut model: Vec<Vec<f64>> = vec![Vec::new(); MODELS.len()];
            for az in (-8..=8).map(|k| (k as f64 * 10.0).to_radians()) {
                for el in (-4..=7).map(|k| (k as f64 * 10.0).to_radians()) {
                    for d in [0.6, 1.0] {
                        let eye = a.centre + Vector3::new(-az.cos() * el.cos(), az.sin() * el.cos(), el.sin()) * d;
                        if eye.z < 0.05 || eye.z > 0.9 || session.reach(&ff3d::geometry::look_at(eye, a.centre), &ff3d::nbv::ur5::HOME).is_none() {
                            continue;
                        }
                        truth.push(true_share(&session, prim, a.centre, a.radius, eye));
                        dist.push(d);
                        for (m, f) in fields.iter().enumerate() {
                            model[m].push(gauss_vis(f, a.centre, a.radius, eye));
                        }
                        model[3].push(occupancy_vis(&occ, a.centre, a.radius, eye));
                        model[4].push(unknown_vis(&occ, &free, &shadow, 0.0, a.centre, a.radius, eye));
                        model[5].push(unknown_vis(&occ, &free, &shadow, 0.5, a.centre, a.radius, eye));
                        model[6].push(surfel_vis(&index, a.centre, a.radius, eye));
                    }
                }
            }
            if truth.is_empty() {
                continue;
            }
            let sel = |d: f64| -> Vec<usize> { (0..truth.len()).filter(|j| dist[*j] == d).collect() };
            let pick = |score: &[f64], d: f64| -> f64 { sel(d).into_iter().max_by(|x, y| score[*x].total_cmp(&score[*y])).map_or(f64::NAN, |j| truth[j]) };
            let best = |d: f64| sel(d).iter().map(|j| truth[*j]).fold(f64::NAN, f64::max);
            let mean = |d: f64| { let s = sel(d); s.iter().map(|j| truth[*j]).sum::<f64>() / s.len() as f64 };
            let per: Vec<[f64; 3]> = model.iter().map(|m| [spearman(m, &truth), pick(m, 0.6), pick(m, 1.0)]).collect();
            eprintln!("seed {seed} apple {i} heavy {:5} eyes {:3}: {}", i < 3, truth.len(), MODELS.iter().zip(&per).map(|(n, r)| format!("{n} {r:.2?}")).collect::<Vec<_>>().join(", "));
            rows.push((i < 3, per, [best(0.6), best(1.0), mean(0.6), mean(1.0)]));
        }
    }
    for heavy in [true, false] {
        let s: Vec<_> = rows.iter().filter(|r| r.0 == heavy).collect();
        let avg = |f: &dyn Fn(&(bool, Vec<[f64; 3]>, [f64; 4])) -> f64| {
            let v: Vec<f64> = s.iter().map(|r| f(r)).filter(|x| !x.is_nan()).collect();
            v.iter().sum::<f64>() / v.len().max(1) as f64
        };
        eprintln!("SUMMARY heavy {heavy} n {}: best 0.6 m {:.2} 1 m {:.2}; mean 0.6 m {:.2} 1 m {:.2}", s.len(), avg(&|r| r.2[0]), avg(&|r| r.2[1]), avg(&|r| r.2[2]), avg(&|r| r.2[3]));
        for (m, name) in MODELS.iter().enumerate() {
            eprintln!("SUMMARY heavy {heavy} {name:>18}: rank corr {:.2}, pick 0.6 m {:.2}, pick 1 m {:.2}", avg(&|r| r.1[m][0]), avg(&|r| r.1[m][1]), avg(&|r| r.1[m][2]));
        }
    }
}
