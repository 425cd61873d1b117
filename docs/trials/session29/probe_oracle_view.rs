//! Session 29 (not in the suite: it prints): how well could some reachable pose see each apple?
//! Scenes 7000-7029 with 9 apples (the trials' scenes; the first three of each scene are the
//! heavily occluded ones, a leaf cluster in front of them). For each apple, camera eyes on
//! spheres around the apple (azimuth −80..80°, elevation −40..70° every 10°, distance 0.6,
//! 0.8, 1.0 m), kept when the UR5 reaches the pose looking at the apple; the apple's visible
//! share there is the share of 300 rays through its disc whose first hit is the apple. Also
//! the same share from the three poses the NBV run took (`camera_path` of
//! `docs/trials/session27/nbv_s7000_fill.json`), against that run's least camera occlusion.
//! Camera heights are held to 0.05–0.9 m (the planner's bounds); `probe_logs/oracle_view_no_height_bound.log`
//! is the first run, without that bound. Copy into `tests/`, then `cargo test --release --test probe_oracle_view -- --ignored --nocapture`.
use ff3d::sim::world::Kind;
use nalgebra::{Point3, Vector3};

fn visible_share(session: &ff3d::sim::scenario::Session, apple: usize, eye: Point3<f64>) -> f64 {
    let a = &session.scene.apples[apple];
    let prim = session.scene.world.primitives.iter().position(|p| matches!(p.kind, Kind::Apple(i) if i as usize == apple)).unwrap() as u32;
    let axis = (a.centre - eye).normalize();
    let u = axis.cross(&Vector3::z()).normalize();
    let v = axis.cross(&u);
    let (mut seen, mut total) = (0, 0);
    // A Fibonacci-like spiral over the disc (uniform area), radius just inside the silhouette.
    for k in 0..300 {
        let rr = a.radius * 0.97 * ((k as f64 + 0.5) / 300.0).sqrt();
        let th = k as f64 * 2.399963;
        let p = a.centre + u * (rr * th.cos()) + v * (rr * th.sin());
        let d = (p - eye).normalize();
        total += 1;
        if let Some(h) = session.scene.world.cast(eye.cast(), d.cast(), 5.0) {
            if h.primitive == Some(prim) {
                seen += 1;
            }
        }
    }
    seen as f64 / total as f64
}

#[test]
#[ignore]
fn probe_oracle_view() {
    let config = ff3d::sim::scenario::SimConfig::default();
    let run: serde_json::Value = serde_json::from_str(&std::fs::read_to_string("docs/trials/session27/nbv_s7000_fill.json").unwrap()).unwrap();
    let mut rows = Vec::new(); // (heavy, taken best, oracle best, least occlusion, fate, fitted)
    for r in run["results"].as_array().unwrap() {
        let seed = r["seed"].as_u64().unwrap();
        let session = ff3d::sim::scenario::Session::new(&config, seed).unwrap();
        let path: Vec<Point3<f64>> = r["camera_path"].as_array().unwrap().iter().map(|c| Point3::new(c[0].as_f64().unwrap(), c[1].as_f64().unwrap(), c[2].as_f64().unwrap())).collect();
        for o in r["apple_outcomes"].as_array().unwrap() {
            let i = o["id"].as_u64().unwrap() as usize;
            let a = &session.scene.apples[i];
            let taken = path.iter().map(|e| visible_share(&session, i, *e)).fold(0.0, f64::max);
            let mut best = (0.0, 0.0, 0.0, 0.0);
            let mut by_dist = [0.0f64; 3];
            for az in (-8..=8).map(|k| (k as f64 * 10.0).to_radians()) {
                for el in (-4..=7).map(|k| (k as f64 * 10.0).to_radians()) {
                    for (di, dist) in [0.6, 0.8, 1.0].into_iter().enumerate() {
                        let eye = a.centre + Vector3::new(-az.cos() * el.cos(), az.sin() * el.cos(), el.sin()) * dist;
                        // The planner's height bounds (nbv.height_min_m 0, height_max_m 0.9), a little clear of the floor.
                        if eye.z < 0.05 || eye.z > 0.9 || session.reach(&ff3d::geometry::look_at(eye, a.centre), &ff3d::nbv::ur5::HOME).is_none() {
                            continue;
                        }
                        let s = visible_share(&session, i, eye);
                        by_dist[di] = by_dist[di].max(s);
                        if s > best.0 {
                            best = (s, az.to_degrees(), el.to_degrees(), dist);
                        }
                    }
                }
            }
            let fate = o["fate"].as_str().unwrap().to_string();
            let fitted = o["estimate"]["sphere_fit"].as_bool().unwrap_or(false);
            eprintln!("seed {seed} apple {i} heavy {} fate {fate:11} fitted {fitted:5} least_occ {:.2} taken_vis {:.2} oracle_vis {:.2} at az {:+.0} el {:+.0} d {:.1} by_dist {:.2} {:.2} {:.2} z {:.2}", i < 3, o["least_occlusion"].as_f64().unwrap(), taken, best.0, best.1, best.2, best.3, by_dist[0], by_dist[1], by_dist[2], a.centre.z);
            rows.push((i < 3, taken, best.0, o["least_occlusion"].as_f64().unwrap(), fate, fitted));
        }
    }
    for heavy in [true, false] {
        let sel: Vec<_> = rows.iter().filter(|r| r.0 == heavy).collect();
        let n = sel.len() as f64;
        let mean = |f: &dyn Fn(&&(bool, f64, f64, f64, String, bool)) -> f64| sel.iter().map(f).sum::<f64>() / n;
        eprintln!("SUMMARY heavy {heavy}: n {n} taken best vis {:.2} oracle best vis {:.2} 1-least_occ {:.2}; oracle >= 0.5: {:.2}, taken >= 0.5: {:.2}; unfitted/missing with oracle >= 0.5: {}", mean(&|r| r.1), mean(&|r| r.2), mean(&|r| 1.0 - r.3), mean(&|r| (r.2 >= 0.5) as u8 as f64), mean(&|r| (r.1 >= 0.5) as u8 as f64), sel.iter().filter(|r| !r.5 && r.2 >= 0.5).count());
    }
}
