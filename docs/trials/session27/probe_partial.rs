//! Session 27's copy of session 26's probe (not in the suite: it prints): how the fits of
//! partly hidden apples do. Copy into `tests/`, then
//! `cargo test --release --test probe_partial -- --ignored --nocapture`.
//! Simulator scenes 7100-7109, the scan path's three poses, five scans merged per pose; every
//! apple with 20 or more returns in some pose. Two fits per apple: all three poses together
//! from a detector-like prior (truth + 5 mm per axis, diameter + 8 mm, normal) and each pose
//! alone from the exact prior; errors binned by the fit's best visible share.
//! Knobs (unset: the code defaults for the tolerance and the gap; no colour fill):
//! `PROBE_TRUE_COLOURS=1`: every return coloured by what it hit instead of the colouriser;
//! `PROBE_MIX=keep_unknown`: true colours, but uncoloured where the colouriser left a return
//! uncoloured; `PROBE_MIX=fix_unknown`: the colouriser's colours, true ones where it left a
//! return uncoloured; `PROBE_P_UNC=p`: `refine.uncoloured_fruit_prior`; `PROBE_TOL=m`:
//! `colorize.depth_tolerance_m`; `PROBE_GAP=g`: `refine.leaf_gap_sigmas`; `PROBE_FILL=mrad`:
//! `refine.fill_radius_mrad` (the colour fill, `fill_uncoloured`), and a count of the filled
//! returns against what they hit (`FILL ...`, every return of every scan).
use ff3d::infer::refine::{fit_sphere_views, reach, return_colours, Neighbour, ReturnColour, ViewRays};
use ff3d::sim::world::Kind;
use nalgebra::{Point3, Vector3};
use rand::SeedableRng;

fn normal(rng: &mut impl rand::Rng) -> f64 {
    let (u1, u2): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random());
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[test]
#[ignore]
fn probe_partial_fits() {
    let mut params = ff3d::params::Params::default();
    if let Some(t) = std::env::var("PROBE_TOL").ok().and_then(|s| s.parse().ok()) { params.colorize.depth_tolerance_m = t; }
    let mut rp = params.refine.to_refine();
    if let Some(g) = std::env::var("PROBE_GAP").ok().and_then(|s| s.parse().ok()) { rp.leaf_gap_sigmas = g; }
    if let Some(p) = std::env::var("PROBE_P_UNC").ok().and_then(|s| s.parse().ok()) { rp.uncoloured_fruit_prior = p; }
    let config = ff3d::sim::scenario::SimConfig::default();
    let seeds: u64 = std::env::var("PROBE_SEEDS").ok().and_then(|s| s.parse().ok()).unwrap_or(10);
    let bins = [0.0, 0.3, 0.4, 0.5, 0.7, 1.01];
    let names = ["noisy prior, 3 poses", "exact prior, each pose"];
    let true_col = std::env::var("PROBE_TRUE_COLOURS").is_ok();
    let nv = names.len();
    // per variant per bin: n, fit centre, prior centre, fit diam abs, prior diam abs, signed diam, along
    let mut acc = vec![vec![[0.0f64; 7]; bins.len() - 1]; nv];
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    // filled: [other right, other wrong (truth other, said fruit), fruit right, fruit wrong], unknown before
    let mut fill_stats = [0usize; 5];
    for seed in 7100u64..7100 + seeds {
        let session = ff3d::sim::scenario::Session::new(&config, seed).unwrap();
        let mut joints = ff3d::nbv::ur5::HOME;
        // per pose: (origin, per variant (xyz, colour) per scan), truth occlusion per apple
        let mut poses = Vec::new();
        for pose in session.scan_path(3) {
            joints = session.reach(&pose, &joints).expect("reachable");
            let views: Vec<_> = (0..5).map(|k| session.simulate_view(k, joints).unwrap()).collect();
            let t_base_lidar = views[0].t_base_camera * session.t_camera_lidar_true;
            let origin = t_base_lidar.translation.vector;
            let mut scans = Vec::new();
            for view in &views {
                let (colored, _) = ff3d::sim::output::colorize_view(&session, view, &params);
                let mut c0 = return_colours(view.lidar.points.len(), &colored, &rp);
                let c1: Vec<ReturnColour> = (0..c0.len()).map(|i| if matches!(view.lidar.primitive[i].map(|k| session.scene.world.primitives[k as usize].kind), Some(Kind::Apple(_))) { ReturnColour::Fruit } else { ReturnColour::Other }).collect();
                let xyz: Vec<[f32; 3]> = view.lidar.points.iter().map(|p| { let q = t_base_lidar * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64); [q.x as f32, q.y as f32, q.z as f32] }).collect();
                let unk0 = c0.iter().filter(|c| **c == ReturnColour::Unknown).count();
                let before = c0.clone();
                if let Some(rad) = std::env::var("PROBE_FILL").ok().and_then(|s| s.parse::<f64>().ok()) {
                    let fp = ff3d::infer::refine::RefineParams { fill_radius_rad: rad * 1e-3, ..rp.clone() };
                    ff3d::infer::refine::fill_uncoloured(&mut c0, &xyz, [origin.x, origin.y, origin.z], &fp);
                }
                // filled near apples: right / wrong
                for i in 0..c0.len() {
                    if before[i] == ReturnColour::Unknown && c0[i] != ReturnColour::Unknown {
                        let k = if c0[i] == c1[i] { 0 } else { 1 };
                        fill_stats[k + 2 * (c1[i] == ReturnColour::Fruit) as usize] += 1;
                    }
                }
                fill_stats[4] += unk0;
                scans.push((xyz, c0, c1));
            }
            let occ: Vec<(f64, u32)> = views[0].truth.iter().map(|t| (t.occlusion, t.lidar_points)).collect();
            poses.push((origin, scans, occ));
        }
        for (ai, apple) in session.scene.apples.iter().enumerate() {
            let least = poses.iter().map(|p| p.2[ai].0).fold(1.0, f64::min);
            let pts = poses.iter().map(|p| p.2[ai].1).max().unwrap_or(0);
            if pts < 20 { continue; }
            let centre = apple.centre.coords;
            let d = 2.0 * apple.radius;
            let prior = centre + Vector3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng)) * 0.005;
            let pd = d + 0.008 * normal(&mut rng);
                        let neighbours = Neighbour::near(session.scene.apples.iter().map(|a| (a.centre.coords.into(), 2.0 * a.radius)), ai, prior, reach(pd));
            let best_pose = (0..poses.len()).min_by(|&a, &b| poses[a].2[ai].0.total_cmp(&poses[b].2[ai].0)).unwrap();
            let (nprior, npd) = (prior, pd);
            for variant in 0..nv {
                let (prior, pd) = if variant == 0 { (nprior, npd) } else { (centre, d) };
                let mut views = Vec::new();
                for (pi, (origin, scans, _)) in poses.iter().enumerate() {
                    let _ = best_pose;
                    let mut merged: Option<ViewRays> = None;
                    for (xyz, c0, c1) in scans {
                        let mix = std::env::var("PROBE_MIX").unwrap_or_default();
                        let cm: Vec<ReturnColour> = c0.iter().zip(c1).map(|(a, b)| match mix.as_str() {
                            "keep_unknown" => if *a == ReturnColour::Unknown { *a } else { *b },
                            "fix_unknown" => if *a == ReturnColour::Unknown { *b } else { *a },
                            _ => if true_col { *b } else { *a },
                        }).collect();
                        let v = ViewRays::select(xyz, &cm, *origin, prior, reach(pd), rp.range_noise_m);
                        match &mut merged { Some(m) => m.merge(v), None => merged = Some(v) }
                    }
                    let m = merged.unwrap();
                    if m.len() >= rp.min_points { views.push((pi, m)); }
                }
                if views.is_empty() { continue; }
                let groups: Vec<Vec<ViewRays>> = if variant >= 1 { views.into_iter().map(|(_, v)| vec![v]).collect() } else { vec![views.into_iter().map(|(_, v)| v).collect()] };
                for g in groups {
                let Some(fit) = fit_sphere_views(&g, prior, pd, &neighbours, &rp) else { continue };
                if least > 0.15 && std::env::var("PROBE_CLEAR").is_ok() { continue; }
                let bv = fit.best_visible();
                let b = bins.windows(2).position(|w| bv >= w[0] && bv < w[1]).unwrap();
                let e = Vector3::from(fit.centre) - centre;
                let u = (centre - poses[0].0).normalize();
                let a = &mut acc[variant][b];
                a[0] += 1.0; a[1] += e.norm(); a[2] += (prior - centre).norm(); a[3] += (fit.diameter - d).abs(); a[4] += (pd - d).abs(); a[5] += fit.diameter - d; a[6] += e.dot(&u);
                }
            }
        }
    }
    eprintln!("FILL truth-other: right {} wrong {}; truth-fruit: right {} wrong {}; unknown before {}", fill_stats[0], fill_stats[1], fill_stats[2], fill_stats[3], fill_stats[4]);
    for v in 0..nv {
        for lo in [0usize, 3] {
            let t = acc[v][lo..].iter().fold([0.0f64; 7], |mut t, a| { for k in 0..7 { t[k] += a[k]; } t });
            eprintln!("{:13} SUMMARY visible >= {:.1}: n {:3} centre {:5.2} diameter {:5.2} signed {:+.2}", names[v], bins[lo], t[0], 1e3 * t[1] / t[0], 1e3 * t[3] / t[0], 1e3 * t[5] / t[0]);
        }
        for b in 0..bins.len() - 1 {
            let a = acc[v][b];
            let n = a[0].max(1.0);
            eprintln!("{:13} visible [{:.1},{:.1}) n {:3}  centre fit {:5.2} prior {:5.2}  diameter fit {:5.2} prior {:5.2}  signed diam {:+.2} along(view0) {:+.2}", names[v], bins[b], bins[b + 1], a[0], 1e3 * a[1] / n, 1e3 * a[2] / n, 1e3 * a[3] / n, 1e3 * a[4] / n, 1e3 * a[5] / n, 1e3 * a[6] / n);
        }
    }
}
