//! Session 28 (not in the suite: it prints): times `fill_uncoloured` alone on five simulated scans
//! (seed 7100, the scan path's first pose; minimum of ten calls). Copy into `tests/`, then
//! `cargo test --release --test probe_fill_time -- --ignored --nocapture`. The hash of the colours
//! shows two builds gave the same result.
use ff3d::infer::refine::{fill_uncoloured, return_colours, ReturnColour};
use std::time::Instant;

#[test]
#[ignore]
fn probe_fill_time() {
    let params = ff3d::params::Params::default();
    let rp = params.refine.to_refine();
    let config = ff3d::sim::scenario::SimConfig::default();
    let session = ff3d::sim::scenario::Session::new(&config, 7100).unwrap();
    let joints = session.reach(&session.scan_path(1)[0], &ff3d::nbv::ur5::HOME).unwrap();
    let mut total = 0.0;
    let mut n = 0;
    for k in 0..5 {
        let view = session.simulate_view(k, joints).unwrap();
        let (colored, _) = ff3d::sim::output::colorize_view(&session, &view, &params);
        let c0 = return_colours(view.lidar.points.len(), &colored, &rp);
        let unk = c0.iter().filter(|c| **c == ReturnColour::Unknown).count();
        let reps = 10;
        let mut c = c0.clone();
        let mut ms = f64::INFINITY;
        for _ in 0..reps {
            c = c0.clone();
            let t = Instant::now();
            fill_uncoloured(&mut c, &view.lidar.points, [0.0; 3], &rp);
            ms = ms.min(t.elapsed().as_secs_f64() * 1e3);
        }
        let left = c.iter().filter(|c| **c == ReturnColour::Unknown).count();
        let h: u64 = c.iter().enumerate().map(|(i, c)| (i as u64 + 1) * (*c as u64 + 1)).sum();
        println!("scan {k}: {} returns, {unk} uncoloured, {left} left, {ms:.2} ms, hash {h}", c.len());
        total += ms;
        n += 1;
    }
    println!("mean {:.2} ms", total / n as f64);
}
