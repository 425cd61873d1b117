//! A trial's per-apple outcomes against the scene's truth and the trial's own counts.

use ff3d::sim::scenario::{Session, SimConfig};
use ff3d::trial::{run_trial, true_view, Detector, Fate, Planner};

#[test]
fn each_apple_of_the_scene_has_one_outcome_that_agrees_with_the_scores() {
    // Seed 7108's map has a false positive near an apple (checked below).
    for seed in [7100, 7108] {
        check_outcomes(seed);
    }
}

fn check_outcomes(seed: u64) {
    let config = SimConfig::default();
    let mut params = ff3d::params::Params::default();
    params.refine.enabled = true;
    let r = run_trial(1, seed, &config, Planner::Sweep, 3, 1, &Detector::Oracle, &params).unwrap();
    let scene = Session::new(&config, seed).unwrap().scene;
    assert_eq!(r.apple_outcomes.len(), scene.apples.len());
    assert_eq!(r.score.apples, scene.apples.len());
    for (o, a) in r.apple_outcomes.iter().zip(&scene.apples) {
        assert!((nalgebra::Vector3::from(o.centre) - a.centre.coords).norm() < 1e-12, "apple {}: the truth's centre", o.id);
        assert!((o.diameter - 2.0 * a.radius).abs() < 1e-12);
        match (o.fate, &o.estimate) {
            (Fate::Found | Fate::Unconfirmed, Some(e)) => {
                let err = (nalgebra::Vector3::from(e.centre) - a.centre.coords).norm() * 1e3;
                assert!((e.centre_error_mm - err).abs() < 1e-9, "apple {}: {} mm reported, {err} mm measured", o.id, e.centre_error_mm);
                assert!((e.diameter_error_mm - (e.diameter - 2.0 * a.radius).abs() * 1e3).abs() < 1e-9);
                // A matched cube overlaps the truth's by IoU 0.25 at least: centres within a diameter.
                assert!(err < 2.0 * a.radius * 1e3);
                if e.sphere_fit {
                    assert!(e.best_visible >= params.refine.min_visible, "apple {}: a trusted fit's best view saw {}", o.id, e.best_visible);
                } else {
                    assert_eq!((e.centre_error_mm, e.diameter_error_mm), (e.detected_centre_error_mm, e.detected_diameter_error_mm), "without a fit the detections' estimate is reported");
                }
            }
            (Fate::Unseen, None) => assert!(o.max_lidar_points < ff3d::train::trainer::MIN_EVAL_POINTS),
            (Fate::Undetected, None) => assert!(o.max_lidar_points >= ff3d::train::trainer::MIN_EVAL_POINTS),
            (Fate::LostInMap, None) => {}
            (fate, estimate) => panic!("apple {}: {fate:?} with estimate {estimate:?}", o.id),
        }
        assert!((0.0..=1.0).contains(&o.least_occlusion));
    }
    let found: Vec<_> = r.apple_outcomes.iter().filter(|o| o.fate == Fate::Found).filter_map(|o| o.estimate.as_ref()).collect();
    assert_eq!(found.len(), r.score.found);
    assert!(r.score.found >= 5, "the oracle finds most of the apples ({} of {})", r.score.found, r.score.apples);
    let mean_centre = found.iter().map(|e| e.centre_error_mm).sum::<f64>() / found.len() as f64;
    assert!((mean_centre - r.score.centre_error_mm).abs() < 1e-9, "{mean_centre} vs {}", r.score.centre_error_mm);
    assert_eq!(found.iter().filter(|e| e.sphere_fit).count(), r.score.sphere_fitted);
    let count = |f: Fate| r.apple_outcomes.iter().filter(|o| o.fate == f).count();
    assert_eq!(count(Fate::Unconfirmed), r.unconfirmed);
    assert_eq!(r.apple_outcomes.iter().filter(|o| o.max_lidar_points >= ff3d::train::trainer::MIN_EVAL_POINTS).count(), r.seen);
    assert!(r.detected >= count(Fate::Found) + count(Fate::LostInMap));
    assert_eq!(r.false_positive_fruits.len(), r.score.false_positives);
    for f in &r.false_positive_fruits {
        let nearest = scene.apples.iter().map(|a| (nalgebra::Vector3::from(f.centre) - a.centre.coords).norm()).fold(f64::INFINITY, f64::min);
        assert!((f.nearest_apple_mm.unwrap() - nearest * 1e3).abs() < 1e-9);
    }
    let near = r.false_positive_fruits.iter().filter(|f| scene.apples.iter().any(|a| (nalgebra::Vector3::from(f.centre) - a.centre.coords).norm() < 2.0 * a.radius));
    assert_eq!(near.count(), r.score.false_positives_near_apples);
    if seed == 7108 {
        assert!(r.score.false_positives_near_apples > 0, "seed 7108 keeps its false positive");
    }
}

#[test]
fn apples_no_fruit_was_confirmed_for_are_unconfirmed_with_their_candidate() {
    let config = SimConfig::default();
    let mut params = ff3d::params::Params::default();
    // More scans than the trial takes: nothing is confirmed, every detected apple is a candidate.
    params.map.min_observations = 4;
    let r = run_trial(1, 7101, &config, Planner::Sweep, 3, 1, &Detector::Oracle, &params).unwrap();
    assert_eq!(r.score.found, 0);
    assert_eq!(r.score.false_positives, 0);
    let unconfirmed: Vec<_> = r.apple_outcomes.iter().filter(|o| o.fate == Fate::Unconfirmed).collect();
    assert!(unconfirmed.len() >= 5, "{} of {} apples unconfirmed", unconfirmed.len(), r.apple_outcomes.len());
    assert_eq!(unconfirmed.len(), r.unconfirmed);
    for o in unconfirmed {
        let e = o.estimate.as_ref().expect("the matching candidate");
        assert!(e.observations < 4, "apple {}: a candidate has fewer scans than the rule ({})", o.id, e.observations);
    }
}

/// The true-view planner's pose, judged by the simulator's pixel-exact occlusion (the render,
/// not the disc ray casts the planner scores with), adds more to the apples' visible shares
/// than the fixed sweep's next poses and than views of the canopy from either side.
#[test]
fn the_true_view_shows_more_of_what_the_first_view_missed_than_other_views() {
    let config = SimConfig::default();
    let nbv = ff3d::params::Params::default().nbv.to_nbv().unwrap();
    let session = Session::new(&config, 7000).unwrap();
    let initial = session.reach(&session.scan_path(1)[0], &ff3d::nbv::ur5::HOME).unwrap();
    let first = session.simulate_view(0, initial).unwrap();
    let seen: Vec<f64> = first.truth.iter().map(|t| 1.0 - t.occlusion).collect();
    assert!(first.truth.iter().enumerate().all(|(i, t)| t.id as usize == i));
    let gain = |q| -> f64 { session.simulate_view(1, q).unwrap().truth.iter().zip(&seen).map(|(t, s)| (1.0 - t.occlusion - s).max(0.0)).sum() };
    let chosen = gain(true_view(&session, &initial, &seen, &nbv).expect("some eye is reachable"));
    let canopy = session.canopy_centre();
    let mut others: Vec<(String, f64)> = session.scan_path(3)[1..].iter().enumerate().map(|(k, pose)| (format!("sweep pose {}", k + 1), gain(session.reach(pose, &initial).unwrap()))).collect();
    for side in [-0.6f64, 0.6] {
        let eye = canopy + nalgebra::Vector3::new(-side.cos(), side.sin(), 0.2) * 0.8;
        let q = session.reach(&ff3d::geometry::look_at(eye, canopy), &initial).expect("the side view is reachable");
        others.push((format!("side view {side:+}"), gain(q)));
    }
    eprintln!("true view {chosen:.2}, {others:.2?}");
    for (name, g) in &others {
        assert!(chosen > *g, "true view adds {chosen:.2} of visible apple, {name} {g:.2}");
    }
}

#[test]
fn apple_views_look_at_an_apple_from_the_planners_distances_within_its_bounds() {
    use rand::SeedableRng;
    let config = SimConfig::default();
    let session = Session::new(&config, 300).unwrap();
    let nbv = ff3d::params::Params::default().nbv.to_nbv().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut current = ff3d::nbv::ur5::HOME;
    let (mut below, mut side) = (0, 0);
    for k in 0..30 {
        let q = ff3d::trial::apple_view(&session, &current, &nbv, &mut rng).expect("some apple view is reachable");
        // The pose the arm holds at the returned joints, not the one asked for.
        let pose = session.camera_at(&q);
        let eye = nalgebra::Point3::from(pose.translation.vector);
        let axis = pose.rotation * nalgebra::Vector3::z();
        let target = session
            .scene
            .apples
            .iter()
            .min_by(|a, b| axis.angle(&(a.centre - eye)).total_cmp(&axis.angle(&(b.centre - eye))))
            .unwrap();
        let d = (target.centre - eye).norm();
        assert!(axis.angle(&(target.centre - eye)) < 1e-3, "view {k}: the optical axis passes an apple's centre");
        assert!(d >= nbv.min_target_distance_m - 1e-6 && d <= nbv.min_target_distance_m + 0.3 + 1e-6, "view {k}: {d} m from its apple");
        assert!(eye.z >= nbv.height_min_m - 1e-6 && eye.z <= nbv.height_max_m + 1e-6, "view {k}: eye at height {}", eye.z);
        below += (eye.z < target.centre.z - 0.2) as usize;
        side += ((eye - target.centre).y.abs() > 0.5 * d) as usize;
        current = q;
    }
    // Unlike the scan arc's, the views come from below and from the sides too.
    assert!(below >= 3 && side >= 3, "{below} views from below, {side} from the side");
}
