//! Session 28 (not in the suite: it prints): what the colour test says of each apple variety's
//! returns. Scenes 7100-7109, the scan path's three poses, one scan each: per variety, the
//! apple's returns that are fruit-coloured, leaf-coloured (`Other`) and uncoloured, before and
//! after the colour fill. Copy into `tests/`, then
//! `cargo test --release --test probe_variety -- --ignored --nocapture`.
use ff3d::infer::refine::{fill_uncoloured, return_colours, ReturnColour};
use ff3d::sim::world::Kind;

#[test]
#[ignore]
fn probe_variety() {
    let params = ff3d::params::Params::default();
    let rp = params.refine.to_refine();
    let config = ff3d::sim::scenario::SimConfig::default();
    // per variety: [fruit, other, unknown] before, after
    let mut counts = [[[0usize; 3]; 2]; 3];
    let mut apples = [0usize; 3];
    for seed in 7100u64..7110 {
        let session = ff3d::sim::scenario::Session::new(&config, seed).unwrap();
        for a in &session.scene.apples {
            apples[a.variety as usize] += 1;
        }
        let mut joints = ff3d::nbv::ur5::HOME;
        for (k, pose) in session.scan_path(3).iter().enumerate() {
            joints = session.reach(pose, &joints).expect("reachable");
            let view = session.simulate_view(k, joints).unwrap();
            let (colored, _) = ff3d::sim::output::colorize_view(&session, &view, &params);
            let before = return_colours(view.lidar.points.len(), &colored, &rp);
            let mut after = before.clone();
            fill_uncoloured(&mut after, &view.lidar.points, [0.0; 3], &rp);
            for i in 0..before.len() {
                if let Some(Kind::Apple(a)) = view.lidar.primitive[i].map(|p| session.scene.world.primitives[p as usize].kind) {
                    let v = session.scene.apples[a as usize].variety as usize;
                    for (stage, c) in [before[i], after[i]].iter().enumerate() {
                        counts[v][stage][match c { ReturnColour::Fruit => 0, ReturnColour::Other => 1, ReturnColour::Unknown => 2 }] += 1;
                    }
                }
            }
        }
    }
    for (v, name) in ["red", "yellow-green", "bicoloured"].iter().enumerate() {
        for (stage, s) in ["colouriser", "after fill"].iter().enumerate() {
            let c = counts[v][stage];
            let n = (c[0] + c[1] + c[2]).max(1) as f64;
            eprintln!("{name:13} ({:2} apples) {s:10}: fruit {:5.1} %  other {:5.1} %  uncoloured {:5.1} %  ({} returns)", apples[v], 100.0 * c[0] as f64 / n, 100.0 * c[1] as f64 / n, 100.0 * c[2] as f64 / n, n);
        }
    }
}
