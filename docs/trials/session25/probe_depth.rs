//! Session 25 probes (not in the suite: they print): where the fits' depth bias in simulated scans
//! comes from. Copy into `tests/`, then `cargo test --release --test probe_depth -- --ignored --nocapture`;
//! `PROBE_NO_LEAVES=1`: the scenes without leaves; `PROBE_NO_WALL=1`: the rosette probe with no
//! return where a ray misses the sphere.
use ff3d::infer::refine::{fit_sphere_views, reach, Neighbour, ReturnColour, ViewRays};
use ff3d::sim::world::Kind;
use nalgebra::{Point3, Vector3};

#[test]
#[ignore]
fn probe_depth_bias() {
    let params = ff3d::params::Params::default();
    let rp = params.refine.to_refine();
    let mut config = ff3d::sim::scenario::SimConfig::default();
    if std::env::var("PROBE_NO_LEAVES").is_ok() {
        config.scene.leaves = 0;
        config.scene.heavy_occlusion_share = 0.0;
        config.scene.neighbour_trees = false;
    }
    let names = ["5 scans, prior +3 mm", "5 scans, prior exact", "1 scan, prior exact", "5 scans, no neighbours", "5 scans, stems ignored"];
    let mut acc = vec![Vec::<(f64, f64)>::new(); names.len()];
    for seed in 7100u64..7112 {
        let session = ff3d::sim::scenario::Session::new(&config, seed).unwrap();
        let mut joints = ff3d::nbv::ur5::HOME;
        for pose in session.scan_path(3) {
            joints = session.reach(&pose, &joints).expect("reachable");
            let views: Vec<_> = (0..5).map(|k| session.simulate_view(k, joints).unwrap()).collect();
            let t_base_lidar = views[0].t_base_camera * session.t_camera_lidar_true;
            let origin = t_base_lidar.translation.vector;
            for (ai, apple) in session.scene.apples.iter().enumerate() {
                let truth = &views[0].truth[ai];
                if truth.occlusion > 0.15 || truth.lidar_points < 50 {
                    continue;
                }
                let centre = apple.centre.coords;
                let d = 2.0 * apple.radius;
                for variant in 0..names.len() {
                    let prior = if variant == 0 { centre + Vector3::new(0.003, -0.003, 0.003) } else { centre };
                    let neighbours = if variant == 3 { vec![] } else { Neighbour::near(session.scene.apples.iter().map(|a| (a.centre.coords.into(), 2.0 * a.radius)), ai, prior, reach(d)) };
                    let scans = if variant == 2 { 1 } else { 5 };
                    let mut merged: Option<ViewRays> = None;
                    for view in &views[..scans] {
                        let mut xyz = Vec::new();
                        let mut colour = Vec::new();
                        for (i, p) in view.lidar.points.iter().enumerate() {
                            let kind = view.lidar.primitive[i].map(|k| session.scene.world.primitives[k as usize].kind);
                            if variant == 4 && matches!(kind, Some(Kind::Stem)) {
                                continue;
                            }
                            let q = t_base_lidar * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                            xyz.push([q.x as f32, q.y as f32, q.z as f32]);
                            colour.push(if matches!(kind, Some(Kind::Apple(_))) { ReturnColour::Fruit } else { ReturnColour::Other });
                        }
                        let v = ViewRays::select(&xyz, &colour, origin, prior, reach(d) + 0.01, rp.range_noise_m);
                        match &mut merged { Some(m) => m.merge(v), None => merged = Some(v) }
                    }
                    let Some(fit) = fit_sphere_views(&[merged.unwrap()], prior, d, &neighbours, &rp) else { continue };
                    let u = (centre - origin).normalize();
                    acc[variant].push(((Vector3::from(fit.centre) - centre).dot(&u) * 1e3, (fit.diameter - d) * 1e3));
                }
            }
        }
    }
    for (name, v) in names.iter().zip(&acc) {
        let n = v.len() as f64;
        let m = |k: usize| v.iter().map(|x| if k == 0 { x.0 } else { x.1 }).sum::<f64>() / n;
        let se = |k: usize| (v.iter().map(|x| (if k == 0 { x.0 } else { x.1 } - m(k)).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt();
        eprintln!("{name:26} n {n:3}  along {:+.2} ± {:.2} mm  diameter {:+.2} ± {:.2} mm", m(0), se(0), m(1), se(1));
    }
}

fn normal(rng: &mut impl rand::Rng) -> f64 {
    let (u1, u2): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random());
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A perfect sphere before a wall, perfect colours, sampled by the simulator's rosette.
#[test]
#[ignore]
fn probe_rosette_bias() {
    use rand::{Rng, SeedableRng};
    let rp = ff3d::params::Params::default().refine.to_refine();
    let lidar = ff3d::sim::sensors::LidarConfig::default();
    let patterns: Vec<Vec<Vector3<f64>>> = (0..5).map(|k| ff3d::sim::sensors::lidar_directions(&lidar, k).unwrap().into_iter().map(|d| d.normalize()).collect()).collect();
    for scans in [1usize, 5] {
        let mut v = Vec::new();
        for seed in 0..60u64 {
            let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
            let r = rng.random_range(0.03..0.047);
            let centre = Vector3::new(1.0, rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2));
            let origin = Vector3::zeros();
            let mut merged: Option<ViewRays> = None;
            for dirs in &patterns[..scans] {
                let (mut xyz, mut colour) = (Vec::new(), Vec::new());
                let axis = centre.normalize();
                for dir in dirs {
                    if dir.dot(&axis) < (1.0f64 - 0.01).max(0.0) { continue; }
                    let along = dir.dot(&centre);
                    let disc = r * r - (centre.norm_squared() - along * along);
                    if disc < 0.0 && std::env::var("PROBE_NO_WALL").is_ok() { continue; }
                    let (t, c) = if disc >= 0.0 { (along - disc.sqrt(), ReturnColour::Fruit) } else { (1.6 / dir.x, ReturnColour::Other) };
                    let p = dir * (t + rp.range_noise_m * normal(&mut rng));
                    xyz.push([p.x as f32, p.y as f32, p.z as f32]);
                    colour.push(c);
                }
                let view = ViewRays::select(&xyz, &colour, origin, centre, reach(2.0 * r) + 0.01, rp.range_noise_m);
                match &mut merged { Some(m) => m.merge(view), None => merged = Some(view) }
            }
            let Some(fit) = fit_sphere_views(&[merged.unwrap()], centre, 2.0 * r, &[], &rp) else { eprintln!("seed {seed}: no fit"); continue };
            v.push(((Vector3::from(fit.centre) - centre).dot(&centre.normalize()) * 1e3, (fit.diameter - 2.0 * r) * 1e3));
        }
        let n = v.len() as f64;
        let m = |k: usize| v.iter().map(|x| if k == 0 { x.0 } else { x.1 }).sum::<f64>() / n;
        let se = |k: usize| (v.iter().map(|x| (if k == 0 { x.0 } else { x.1 } - m(k)).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt();
        eprintln!("rosette, {scans} scan(s): along {:+.2} ± {:.2} mm  diameter {:+.2} ± {:.2} mm", m(0), se(0), m(1), se(1));
    }
}
