//! Session 30 (not in the suite: it prints): could any model of what the initial view
//! observed point to the views that see an apple? The upper bound of such a model: the exact
//! scene, but only the primitives the initial pose's five Lidar scans returned from (at least
//! `MIN_RETURNS`), the apple itself, and the ground. For each apple of scenes 7000-7014, over
//! the eyes of `docs/trials/session29/probe_oracle_view.rs` (reachable, camera height
//! 0.05-0.9 m), the visible share against that known scene against the true share; per apple
//! the rank correlation and the true share at the known scene's best eye (at 0.6 and 1.0 m),
//! against the best and mean there. Copy into `tests/`, then
//! `cargo test --release --test probe_known_geometry -- --ignored --nocapture`.
use ff3d::sim::world::{Kind, World};
use nalgebra::{Point3, Vector3};
use std::collections::HashMap;

const MIN_RETURNS: usize = 3;

fn visible_share(world: &World, prim: u32, centre: Point3<f64>, radius: f64, eye: Point3<f64>) -> f64 {
    let axis = (centre - eye).normalize();
    let u = axis.cross(&Vector3::z()).normalize();
    let v = axis.cross(&u);
    let mut seen = 0;
    for k in 0..200 {
        let rr = radius * 0.97 * ((k as f64 + 0.5) / 200.0).sqrt();
        let th = k as f64 * 2.399963;
        let p = centre + u * (rr * th.cos()) + v * (rr * th.sin());
        if let Some(h) = world.cast(eye.cast(), (p - eye).normalize().cast(), 5.0) {
            seen += (h.primitive == Some(prim)) as usize;
        }
    }
    seen as f64 / 200.0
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

#[test]
#[ignore]
fn probe_known_geometry() {
    let config = ff3d::sim::scenario::SimConfig::default();
    // (heavy, rank corr, [best, mean, known's pick] at 0.6 m, same at 1.0 m)
    let mut rows: Vec<(bool, f64, [f64; 3], [f64; 3])> = Vec::new();
    for seed in 7000u64..7015 {
        let session = ff3d::sim::scenario::Session::new(&config, seed).unwrap();
        let joints = session.reach(&session.scan_path(1)[0], &ff3d::nbv::ur5::HOME).unwrap();
        let mut returns: HashMap<u32, usize> = HashMap::new();
        for scan in 0..5 {
            let view = session.simulate_view(scan, joints).unwrap();
            for p in view.lidar.primitive.iter().flatten() {
                *returns.entry(*p).or_default() += 1;
            }
        }
        let world = &session.scene.world;
        for (i, a) in session.scene.apples.iter().enumerate() {
            let prim = world.primitives.iter().position(|p| matches!(p.kind, Kind::Apple(j) if j as usize == i)).unwrap() as u32;
            // The known scene: observed primitives and this apple, the apple keeping its id.
            let mut ids: Vec<u32> = (0..world.primitives.len() as u32).filter(|k| *k == prim || returns.get(k).copied().unwrap_or(0) >= MIN_RETURNS).collect();
            ids.sort();
            let known = World::new(ids.iter().map(|k| world.primitives[*k as usize].clone()).collect(), world.ground_z);
            let known_prim = ids.iter().position(|k| *k == prim).unwrap() as u32;
            let (mut truth, mut model, mut dist) = (Vec::new(), Vec::new(), Vec::new());
            for az in (-8..=8).map(|k| (k as f64 * 10.0).to_radians()) {
                for el in (-4..=7).map(|k| (k as f64 * 10.0).to_radians()) {
                    for d in [0.6, 1.0] {
                        let eye = a.centre + Vector3::new(-az.cos() * el.cos(), az.sin() * el.cos(), el.sin()) * d;
                        if eye.z < 0.05 || eye.z > 0.9 || session.reach(&ff3d::geometry::look_at(eye, a.centre), &ff3d::nbv::ur5::HOME).is_none() {
                            continue;
                        }
                        truth.push(visible_share(world, prim, a.centre, a.radius, eye));
                        model.push(visible_share(&known, known_prim, a.centre, a.radius, eye));
                        dist.push(d);
                    }
                }
            }
            if truth.is_empty() {
                continue;
            }
            let at = |d: f64| -> [f64; 3] {
                let sel: Vec<usize> = (0..truth.len()).filter(|j| dist[*j] == d).collect();
                if sel.is_empty() {
                    return [f64::NAN; 3];
                }
                let best = sel.iter().map(|j| truth[*j]).fold(0.0, f64::max);
                let mean = sel.iter().map(|j| truth[*j]).sum::<f64>() / sel.len() as f64;
                // Ties in the model (many eyes fully clear) go to the one nearest the mean view.
                let pick = *sel.iter().max_by(|x, y| model[**x].total_cmp(&model[**y])).unwrap();
                [best, mean, truth[pick]]
            };
            let rho = spearman(&model, &truth);
            let (near, far) = (at(0.6), at(1.0));
            eprintln!("seed {seed} apple {i} heavy {:5} eyes {:3}: rank corr {rho:+.2}; 0.6 m best/mean/pick {near:.2?}; 1 m {far:.2?}", i < 3, truth.len());
            rows.push((i < 3, rho, near, far));
        }
    }
    for heavy in [true, false] {
        let s: Vec<_> = rows.iter().filter(|r| r.0 == heavy && !r.1.is_nan()).collect();
        let mean = |f: &dyn Fn(&(bool, f64, [f64; 3], [f64; 3])) -> f64| {
            let v: Vec<f64> = s.iter().map(|r| f(r)).filter(|x| !x.is_nan()).collect();
            v.iter().sum::<f64>() / v.len().max(1) as f64
        };
        eprintln!(
            "SUMMARY heavy {heavy} n {}: rank corr {:.2}; 0.6 m best {:.2} mean {:.2} known's pick {:.2}; 1 m best {:.2} mean {:.2} known's pick {:.2}",
            s.len(), mean(&|r| r.1), mean(&|r| r.2[0]), mean(&|r| r.2[1]), mean(&|r| r.2[2]), mean(&|r| r.3[0]), mean(&|r| r.3[1]), mean(&|r| r.3[2])
        );
    }
}
