//! Session 26 probe (not in the suite: it prints): what the colouriser makes of the returns
//! within 3 cm of an apple's surface (scenes 7100-7105, the scan path's three poses, two scans
//! each), by what they hit. Copy into `tests/`, then
//! `cargo test --release --test probe_confusion -- --ignored --nocapture`.
use ff3d::infer::refine::{return_colours, ReturnColour};
use ff3d::sim::world::Kind;
use nalgebra::Point3;

#[test]
#[ignore]
fn probe_colour_confusion() {
    let params = ff3d::params::Params::default();
    let rp = params.refine.to_refine();
    let config = ff3d::sim::scenario::SimConfig::default();
    // [kind: apple-own, leaf, other][colour: fruit, other, unknown]
    let mut m = [[0usize; 3]; 3];
    for seed in 7100u64..7106 {
        let session = ff3d::sim::scenario::Session::new(&config, seed).unwrap();
        let mut joints = ff3d::nbv::ur5::HOME;
        for pose in session.scan_path(3) {
            joints = session.reach(&pose, &joints).expect("reachable");
            for k in 0..2 {
                let view = session.simulate_view(k, joints).unwrap();
                let t_base_lidar = view.t_base_camera * session.t_camera_lidar_true;
                let (colored, _) = ff3d::sim::output::colorize_view(&session, &view, &params);
                let colour = return_colours(view.lidar.points.len(), &colored, &rp);
                for (i, p) in view.lidar.points.iter().enumerate() {
                    let q = t_base_lidar * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                    let Some(ai) = session.scene.apples.iter().position(|a| (q - a.centre).norm() < a.radius + 0.03) else { continue };
                    let kind = view.lidar.primitive[i].map(|k| session.scene.world.primitives[k as usize].kind);
                    let row = match kind { Some(Kind::Apple(j)) if j as usize == ai => 0, Some(Kind::Leaf { .. }) => 1, _ => 2 };
                    let col = match colour[i] { ReturnColour::Fruit => 0, ReturnColour::Other => 1, ReturnColour::Unknown => 2 };
                    m[row][col] += 1;
                }
            }
        }
    }
    for (name, r) in ["apple (own)", "leaf", "other"].iter().zip(&m) {
        let n: usize = r.iter().sum();
        eprintln!("{name:12} n {n:7}  fruit {:5.1} %  other {:5.1} %  unknown {:5.1} %", 100.0 * r[0] as f64 / n as f64, 100.0 * r[1] as f64 / n as f64, 100.0 * r[2] as f64 / n as f64);
    }
}
