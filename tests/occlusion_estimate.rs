//! The paper's voxel-projection occlusion estimate against the render's exact ratio.

use ff3d::params::Params;
use ff3d::sim::scenario::{Session, SimConfig};
use ff3d::train::occlusion::estimate_occlusion;

#[test]
fn voxel_estimate_tracks_the_exact_occlusion() {
    let c = SimConfig::default();
    let mut diffs = Vec::new();
    let margins = [0.01, 0.03, 0.05, 0.07];
    let mut per_margin = vec![Vec::new(); margins.len()];
    for seed in 0..3 {
        let s = Session::new(&c, 500 + seed).unwrap();
        let v = &s.run_scan_path(1, |_| {}).unwrap()[0];
        let (colored, _) = ff3d::sim::output::colorize_view(&s, v, &Params::default());
        for t in v.truth.iter().filter(|t| t.lidar_points >= 30 && t.projected_pixels > 0) {
            for (k, m) in margins.iter().enumerate() {
                if let Some(e) = estimate_occlusion(&colored.xyz, t.centre_camera, t.diameter / 2.0, &s.camera, 0.01, *m) {
                    per_margin[k].push(e - t.occlusion);
                    if *m == ff3d::sim::output::OCCLUSION_MARGIN_M {
                        diffs.push(e - t.occlusion);
                    }
                }
            }
        }
    }
    for (m, d) in margins.iter().zip(&per_margin) {
        let mae = d.iter().map(|x| x.abs()).sum::<f64>() / d.len() as f64;
        let bias = d.iter().sum::<f64>() / d.len() as f64;
        eprintln!("margin {m:.2} m: {} fruits, mean |estimate - exact| {mae:.3}, bias {bias:+.3}", d.len());
    }
    let mae = diffs.iter().map(|x| x.abs()).sum::<f64>() / diffs.len() as f64;
    assert!(diffs.len() >= 15);
    assert!(mae < 0.25, "mean |estimate - exact| = {mae:.3}");
}
