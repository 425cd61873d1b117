//! Session 25's probes of the sphere fit's bias (not part of the test suite: they print,
//! they do not assert). To run: copy into `tests/` and
//! `cargo test --release --test probe_bias -- --ignored --nocapture`.
//! - `probe_diameter_bias`: simulator scenes (seeds 7100-7105; 7100-7129 for the 142-apple
//!   figures), the scan path's three poses, five scans each, the apples under 15 % occluded;
//!   prior = truth + 3 mm per axis, truth's diameter; colours from the colouriser or from
//!   what each return hit.
//! - `probe_synthetic_bias`: a sphere before a wall, random rays, perfect colours, 150 scenes.
//! - `probe_edge_colours`: which colour the colouriser gives apple returns, by their distance
//!   from the apple's axis over its radius.
use ff3d::infer::refine::{fit_sphere_views, reach, return_colours, Neighbour, ReturnColour, ViewRays};
use ff3d::sim::world::Kind;
use nalgebra::{Point3, Vector3};

#[test]
#[ignore]
fn probe_diameter_bias() {
    let params = ff3d::params::Params::default();
    let rp = params.refine.to_refine();
    let config = ff3d::sim::scenario::SimConfig::default();
    // per variant: (n, sum signed diam, sum abs diam, sum centre err, sum along)
    let mut acc = [[0.0f64; 6]; 4];
    let names = ["colouriser", "oracle colour of coloured", "oracle colour of all", "colouriser, prior -5mm"];
    for seed in 7100u64..7106 {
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
                let prior = centre + Vector3::new(0.003, -0.003, 0.003);
                let d = 2.0 * apple.radius;
                let neighbours = Neighbour::near(session.scene.apples.iter().map(|a| (a.centre.coords.into(), 2.0 * a.radius)), ai, prior, reach(d));
                for variant in 0..4 {
                    let mut merged: Option<ViewRays> = None;
                    for view in &views {
                        let (colored, _) = ff3d::sim::output::colorize_view(&session, view, &params);
                        let mut colour = return_colours(view.lidar.points.len(), &colored, &rp);
                        let is_apple = |i: usize| matches!(view.lidar.primitive[i].map(|k| session.scene.world.primitives[k as usize].kind), Some(Kind::Apple(_)));
                        if variant == 1 || variant == 2 {
                            for i in 0..colour.len() {
                                if colour[i] != ReturnColour::Unknown || variant == 2 {
                                    colour[i] = if is_apple(i) { ReturnColour::Fruit } else { ReturnColour::Other };
                                }
                            }
                        }
                        let xyz: Vec<[f32; 3]> = view.lidar.points.iter().map(|p| { let q = t_base_lidar * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64); [q.x as f32, q.y as f32, q.z as f32] }).collect();
                        let v = ViewRays::select(&xyz, &colour, origin, prior, reach(d) + 0.01, rp.range_noise_m);
                        match &mut merged { Some(m) => m.merge(v), None => merged = Some(v) }
                    }
                    let pd = if variant == 3 { d - 0.005 } else { d };
                    let Some(fit) = fit_sphere_views(&[merged.unwrap()], prior, pd, &neighbours, &rp) else { continue };
                    let e = Vector3::from(fit.centre) - centre;
                    let u = (centre - origin).normalize();
                    let a = &mut acc[variant];
                    a[0] += 1.0; a[1] += fit.diameter - d; a[2] += (fit.diameter - d).abs(); a[3] += e.norm(); a[4] += e.dot(&u); a[5] += fit.best_visible();
                }
            }
        }
    }
    for (v, a) in acc.iter().enumerate() {
        let n = a[0];
        eprintln!("{:28} n {:3}  diameter signed {:+.2} mm abs {:.2} mm  centre {:.2} mm along view {:+.2} mm  visible {:.2}", names[v], n, 1e3 * a[1] / n, 1e3 * a[2] / n, 1e3 * a[3] / n, 1e3 * a[4] / n, a[5] / n);
    }
}

fn normal(rng: &mut impl rand::Rng) -> f64 {
    let (u1, u2): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random());
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Synthetic: a sphere before a wall, random ray directions (uniform over a cone), perfect colours.
#[test]
#[ignore]
fn probe_synthetic_bias() {
    use rand::{Rng, SeedableRng};
    let rp = ff3d::params::Params::default().refine.to_refine();
    eprintln!("edge shift {:.3} mm", 1e3 * ff3d::infer::refine::edge_shift(rp.range_noise_m));
    for (label, rays, wall) in [("600 rays, wall 0.6 m behind", 600usize, 0.6), ("2400 rays, wall 0.6 m behind", 2400, 0.6), ("600 rays, wall 5 cm behind", 600, 0.05)] {
        let (mut n, mut signed, mut abs, mut along, mut along2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for seed in 0..150u64 {
            let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
            let r = rng.random_range(0.03..0.047);
            let centre = Vector3::new(rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05), 1.0);
            let origin = Vector3::zeros();
            let axis = centre.normalize();
            let u = axis.cross(&Vector3::y()).normalize();
            let v = axis.cross(&u);
            let half = (r + 0.03) / 1.0;
            let (mut xyz, mut colour) = (Vec::new(), Vec::new());
            // rays per unit solid angle so that `rays` fall on the disc
            let total = (rays as f64 * (half * half) / (r * r) * 4.0 / std::f64::consts::PI) as usize;
            for _ in 0..total {
                let (a, b) = (rng.random_range(-half..half), rng.random_range(-half..half));
                let dir = (axis + u * a + v * b).normalize();
                let q = centre - origin;
                let along = dir.dot(&q);
                let disc = r * r - (q.norm_squared() - along * along);
                let (t, c) = if disc >= 0.0 { (along - disc.sqrt(), ReturnColour::Fruit) } else { ((centre.z + r + wall) / dir.z, ReturnColour::Other) };
                let p = origin + dir * (t + rp.range_noise_m * normal(&mut rng));
                xyz.push([p.x as f32, p.y as f32, p.z as f32]);
                colour.push(c);
            }
            let prior = centre + Vector3::new(0.003, -0.003, 0.003);
            let view = ViewRays::select(&xyz, &colour, origin, prior, reach(2.0 * r) + 0.01, rp.range_noise_m);
            let fit = fit_sphere_views(&[view], prior, 2.0 * r, &[], &rp).unwrap();
            n += 1.0;
            signed += fit.diameter - 2.0 * r;
            abs += (fit.diameter - 2.0 * r).abs();
            let a = (Vector3::from(fit.centre) - centre).dot(&axis);
            along += a; along2 += a * a;
        }
        eprintln!("{label:32} diameter signed {:+.2} mm abs {:.2} mm  along {:+.2} ± {:.2} mm", 1e3 * signed / n, 1e3 * abs / n, 1e3 * along / n, 1e3 * ((along2 / n - (along / n).powi(2)) / n).sqrt());
    }
}

/// Where the colouriser gives apple returns a colour that is not the fruit's: by the
/// return's distance from the apple's axis (as seen from the Lidar) over the radius.
#[test]
#[ignore]
fn probe_edge_colours() {
    let params = ff3d::params::Params::default();
    let rp = params.refine.to_refine();
    let config = ff3d::sim::scenario::SimConfig::default();
    let mut bins = [[0usize; 4]; 10]; // per rho/r bin: fruit, other, unknown, other-with-kind-seen
    for seed in 7100u64..7104 {
        let session = ff3d::sim::scenario::Session::new(&config, seed).unwrap();
        let mut joints = ff3d::nbv::ur5::HOME;
        for pose in session.scan_path(3) {
            joints = session.reach(&pose, &joints).expect("reachable");
            let view = session.simulate_view(0, joints).unwrap();
            let t_base_lidar = view.t_base_camera * session.t_camera_lidar_true;
            let origin = t_base_lidar.translation.vector;
            let (colored, _) = ff3d::sim::output::colorize_view(&session, &view, &params);
            let colour = return_colours(view.lidar.points.len(), &colored, &rp);
            for (i, p) in view.lidar.points.iter().enumerate() {
                let Some(Kind::Apple(a)) = view.lidar.primitive[i].map(|k| session.scene.world.primitives[k as usize].kind) else { continue };
                let apple = &session.scene.apples[a as usize];
                if view.truth[a as usize].occlusion > 0.3 { continue; }
                let q = t_base_lidar * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                let dir = (q.coords - origin).normalize();
                let c = apple.centre.coords - origin;
                let along = dir.dot(&c);
                let rho = (c.norm_squared() - along * along).max(0.0).sqrt() / apple.radius;
                let b = ((rho * 10.0) as usize).min(9);
                bins[b][match colour[i] { ReturnColour::Fruit => 0, ReturnColour::Other => 1, ReturnColour::Unknown => 2 }] += 1;
            }
        }
    }
    for (b, c) in bins.iter().enumerate() {
        let n = (c[0] + c[1] + c[2]).max(1) as f64;
        eprintln!("rho/r {:.1}-{:.1}: {:5} returns, fruit {:.3} other {:.3} unknown {:.3}", b as f64 / 10.0, (b + 1) as f64 / 10.0, n, c[0] as f64 / n, c[1] as f64 / n, c[2] as f64 / n);
    }
}

