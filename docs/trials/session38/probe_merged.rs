//! Session 38 (not in the suite: it prints): would detecting on the merged cloud of a pose's
//! scans find the apples the single scans miss? For each apple of scenes 7000-7007 at the
//! trials' initial view (ten scans), the scans whose own detections match it (IoU >= 0.25 of the
//! diameter cubes, as the trials score), and whether the detections on the merged cloud of the
//! first 3, 5 and all 10 scans match it; the merged clouds' detections that match no apple; and
//! the network's centre error (best-matching box) on the apples both find. A first version
//! without the centre errors ran on scenes 7000-7014 (`probe_merged_15scenes.log`; this one's
//! output is `probe_merged_8scenes_centres.log`, whose first line still says "15 scenes": the
//! label was fixed after it ran). Copy into `tests/`, then
//! `cargo test --release --test probe_merged -- --ignored --nocapture`.
use ff3d::geometry::boxes::{iou, Box3};
use ff3d::infer::cpu::CpuModel;
use ff3d::params::Params;
use ff3d::sensor::colorize::ColoredPoints;

fn cube(c: [f64; 3], d: f64) -> Box3 {
    Box3::from_center_size(c, [d; 3])
}

/// Centre error (mm) of the detection that matches the apple best, if one does.
fn centre_error(dets: &[ff3d::infer::Detection], t: &ff3d::sim::sensors::AppleTruth) -> Option<f64> {
    dets.iter()
        .map(|d| (iou(&cube(d.center, d.diameter), &cube(t.centre_camera, t.diameter)), d))
        .filter(|(v, _)| *v >= 0.25)
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, d)| ((0..3).map(|k| (d.center[k] - t.centre_camera[k]).powi(2)).sum::<f64>()).sqrt() * 1e3)
}

#[test]
#[ignore]
fn probe_merged() {
    let params = Params::default();
    let w = ff3d::model::weights::Weights::load(std::path::Path::new(&params.detect.weights)).unwrap();
    let model = CpuModel::from_weights(&w).unwrap();
    let dp = params.detect.to_detect();
    let config = ff3d::sim::scenario::SimConfig::default();
    let windows = [3usize, 5, 10];
    // Per apple: (max points in a scan, scans detected, merged found per window)
    let mut rows: Vec<(u32, usize, Vec<bool>)> = Vec::new();
    let mut false_pos = vec![0usize; windows.len() + 1];
    let mut times = vec![0.0f64; windows.len() + 1];
    // Per apple matched both ways: (mean single-scan centre error, merged centre error per window)
    let mut errors: Vec<(f64, Vec<Option<f64>>)> = Vec::new();
    for seed in 7000u64..7008 {
        let session = ff3d::sim::scenario::Session::new(&config, seed).unwrap();
        let joints = session.reach(&session.scan_path(1)[0], &ff3d::nbv::ur5::HOME).unwrap();
        let mut clouds: Vec<ColoredPoints> = Vec::new();
        let mut truth = Vec::new();
        let mut per_scan: Vec<(u32, usize)> = Vec::new();
        let mut single_err: Vec<Vec<f64>> = Vec::new();
        for scan in 0..10 {
            let view = session.simulate_view(scan, joints).unwrap();
            let (colored, _) = ff3d::sim::output::colorize_view(&session, &view, &params);
            let input = ff3d::infer::detector_input(&colored, &model.graph.config, params.detect.max_points as usize);
            let t0 = std::time::Instant::now();
            let dets = model.detect(&input.xyz, &input.rgb, &dp).unwrap();
            times[0] += t0.elapsed().as_secs_f64();
            if per_scan.is_empty() {
                per_scan = vec![(0, 0); view.truth.len()];
                single_err = vec![Vec::new(); view.truth.len()];
            }
            for (i, t) in view.truth.iter().enumerate() {
                single_err[i].extend(centre_error(&dets, t));
            }
            for (i, t) in view.truth.iter().enumerate() {
                per_scan[i].0 = per_scan[i].0.max(t.lidar_points);
                per_scan[i].1 += dets.iter().any(|d| iou(&cube(d.center, d.diameter), &cube(t.centre_camera, t.diameter)) >= 0.25) as usize;
            }
            false_pos[0] += dets.iter().filter(|d| !view.truth.iter().any(|t| iou(&cube(d.center, d.diameter), &cube(t.centre_camera, t.diameter)) >= 0.25)).count();
            truth = view.truth.clone();
            clouds.push(colored);
        }
        let mut merged_found = vec![vec![false; windows.len()]; truth.len()];
        let mut merged_err = vec![vec![None; windows.len()]; truth.len()];
        for (k, n) in windows.iter().enumerate() {
            let mut merged = ColoredPoints::default();
            for c in &clouds[..*n] {
                merged.xyz.extend_from_slice(&c.xyz);
                merged.rgb.extend_from_slice(&c.rgb);
                merged.hidden_xyz.extend_from_slice(&c.hidden_xyz);
            }
            let input = ff3d::infer::detector_input(&merged, &model.graph.config, params.detect.max_points as usize);
            let t0 = std::time::Instant::now();
            let dets = model.detect(&input.xyz, &input.rgb, &dp).unwrap();
            times[k + 1] += t0.elapsed().as_secs_f64();
            for (i, t) in truth.iter().enumerate() {
                merged_found[i][k] = dets.iter().any(|d| iou(&cube(d.center, d.diameter), &cube(t.centre_camera, t.diameter)) >= 0.25);
                merged_err[i][k] = centre_error(&dets, t);
            }
            false_pos[k + 1] += dets.iter().filter(|d| !truth.iter().any(|t| iou(&cube(d.center, d.diameter), &cube(t.centre_camera, t.diameter)) >= 0.25)).count();
        }
        for (i, e) in single_err.iter().enumerate() {
            if !e.is_empty() {
                errors.push((e.iter().sum::<f64>() / e.len() as f64, merged_err[i].clone()));
            }
        }
        for (i, (pts, n)) in per_scan.into_iter().enumerate() {
            rows.push((pts, n, merged_found[i].clone()));
        }
        eprintln!("scene {seed} done");
    }
    println!("apples {} (8 scenes, initial view, 10 scans); detect seconds single {:.1}, merged {:?}", rows.len(), times[0] / 80.0, times[1..].iter().map(|t| t / 8.0).collect::<Vec<_>>());
    println!("false positives: single scans {} (per scan {:.2}), merged {:?} (per cloud)", false_pos[0], false_pos[0] as f64 / 80.0, false_pos[1..].iter().map(|f| *f as f64 / 8.0).collect::<Vec<_>>());
    for k in 0..windows.len() {
        let both: Vec<_> = errors.iter().filter_map(|(s, m)| m[k].map(|m| (*s, m))).collect();
        let n = both.len() as f64;
        println!("centre error, apples some single scan and the merged {} detect: {} apples, single scans {:.1} mm (mean over scans), merged {:.1} mm", windows[k], both.len(), both.iter().map(|b| b.0).sum::<f64>() / n, both.iter().map(|b| b.1).sum::<f64>() / n);
    }
    for (lo, hi) in [(0, 1), (1, 5), (5, 10), (10, 30), (30, 100), (100, u32::MAX)] {
        let b: Vec<_> = rows.iter().filter(|r| r.0 >= lo && r.0 < hi).collect();
        if b.is_empty() {
            continue;
        }
        let hist: Vec<usize> = [0, 1, 3, 5, 11].windows(2).map(|w| b.iter().filter(|r| r.1 >= w[0] && r.1 < w[1]).count()).collect();
        let merged: Vec<usize> = (0..windows.len()).map(|k| b.iter().filter(|r| r.2[k]).count()).collect();
        let merged_among_under5: Vec<usize> = (0..windows.len()).map(|k| b.iter().filter(|r| r.1 < 5 && r.2[k]).count()).collect();
        let lost_by_merge: Vec<usize> = (0..windows.len()).map(|k| b.iter().filter(|r| r.1 >= 5 && !r.2[k]).count()).collect();
        println!(
            "max points in a scan [{lo}, {hi}): {} apples; scans detected 0 / 1-2 / 3-4 / 5-10: {hist:?}; merged 3/5/10 detect {merged:?}, of those detected in < 5 scans {merged_among_under5:?}, missed though >= 5 scans {lost_by_merge:?}",
            b.len()
        );
    }
}
