//! `ff3d nbv` (JSON in, JSON out) and `ff3d trial` end to end.

use std::io::Write;
use std::process::{Command, Stdio};

fn ff3d() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ff3d"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

/// Runs `ff3d nbv --input -` on `scene`; (success, stdout, stderr).
fn nbv(scene: &str) -> (bool, String, String) {
    let mut child = ff3d().args(["nbv", "--input", "-"]).stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    child.stdin.take().unwrap().write_all(scene.as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// A leaf wall between the camera and two apples: one Gaussian in front of the first apple.
fn scene(extra_params: &str) -> String {
    format!(
        r#"{{
  "gaussians": [
    {{"mean": [0.85, 0.0, 0.35], "cov": [[0.0004, 0, 0], [0, 0.0009, 0], [0, 0, 0.0009]]}},
    {{"mean": [0.9, 0.3, 0.5], "rotation": [0, 0, 0, 1], "scale": [0.01, 0.02, 0.02]}}
  ],
  "fruits": [{{"center": [1.0, 0.0, 0.35], "radius": 0.04, "id": 7}}, {{"center": [1.0, -0.25, 0.3], "radius": 0.035}}],
  "camera": {{"position": [0.3, 0.0, 0.35], "orientation": [-0.5, 0.5, -0.5, 0.5]}},
  "params": {{{extra_params}}}
}}"#
    )
}

#[test]
fn nbv_plans_a_reachable_view_that_sees_the_hidden_apple_better() {
    for model in ["paper", "beer_lambert"] {
        let (ok, out, err) = nbv(&scene(&format!(r#""model": "{model}""#)));
        assert!(ok, "{err}");
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        let occ = v["occlusion"].as_array().unwrap();
        assert_eq!(occ.len(), 2);
        // The first apple sits straight behind the Gaussian; the second is clear.
        assert!(occ[0].as_f64().unwrap() > 10.0 * occ[1].as_f64().unwrap().max(1e-12), "{out}");
        assert_eq!(v["under_observed"], serde_json::json!([7]));
        let best = &v["best_view"];
        assert_eq!(best["joints"].as_array().unwrap().len(), 6);
        assert_eq!(best["reachable"], true);
        assert_eq!(v["status"], "Optimised");
        let (before, after) = (v["information_gain"]["before"].as_f64().unwrap(), v["information_gain"]["after"].as_f64().unwrap());
        assert!(after > before, "{model}: IG {before} -> {after}");
        let occ_after = v["occlusion_after"][0].as_f64().unwrap();
        assert!(occ_after < occ[0].as_f64().unwrap(), "{model}: the hidden apple is no less occluded from the new view");
        assert!(v["iterations"].as_u64().unwrap() > 0 && v["time_ms"].as_f64().unwrap() >= 0.0);
    }
    // The hidden apple with a trusted sphere fit is no target (nbv.skip_fitted), unless the
    // parameter is off.
    let fitted = scene(r#""skip_fitted": true"#).replace(r#""id": 7}"#, r#""id": 7, "sphere_fit": true}"#);
    let (ok, out, err) = nbv(&fitted);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!((v["under_observed"].clone(), v["targets"].clone(), v["status"].clone()), (serde_json::json!([]), serde_json::json!([7, 1]), serde_json::json!("NothingToObserve")), "{out}");
    let (ok, out, err) = nbv(&fitted.replace(r#""skip_fitted": true"#, r#""skip_fitted": false"#));
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!((v["under_observed"].clone(), v["targets"].clone()), (serde_json::json!([7]), serde_json::json!([7])), "{out}");
}

#[test]
fn nbv_counts_the_targets_outside_the_image_when_given_the_intrinsics() {
    let image = r#""orientation": [-0.5, 0.5, -0.5, 0.5], "image": {"width": 1280, "height": 720, "k": [910, 0, 639.5, 0, 910, 359.5, 0, 0, 1]}"#;
    for (params, framed) in [("", false), (r#""frame_term": true"#, true)] {
        let with_image = scene(params).replace(r#""orientation": [-0.5, 0.5, -0.5, 0.5]"#, image);
        let (ok, out, err) = nbv(&with_image);
        assert!(ok, "{err}");
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        assert_eq!(v["status"], "Optimised", "{out}");
        // One target, and the camera looks at it.
        assert_eq!(v["targets_outside_frame"], 0, "frame term {framed}: {out}");
    }
    // Without the intrinsics the field of view is not known: nothing counted, and the frame
    // term, which needs them, is refused rather than silently left out.
    let (ok, out, err) = nbv(&scene(""));
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["targets_outside_frame"], serde_json::Value::Null, "{out}");
    let (ok, _, err) = nbv(&scene(r#""frame_term": true"#));
    assert!(!ok && err.contains("frame_term needs camera.image"), "{err}");
    // No fruit at all: nothing to observe (not "no start was reachable").
    let (ok, out, err) = nbv(r#"{"fruits": [], "camera": {"position": [0.3, 0, 0.35], "orientation": [-0.5, 0.5, -0.5, 0.5]}}"#);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["status"], "NothingToObserve", "{out}");
    assert_eq!(v["best_view"]["reachable"], true, "the IK's own joints hold the camera: {out}");
    // A hand-rounded quaternion tf2 takes (|q|² − 1 below 0.01) is taken and normalised.
    let (ok, out, err) = nbv(r#"{"fruits": [], "camera": {"position": [0.3, 0, 0.35], "orientation": [-0.5, 0.5, -0.5, 0.5]}, "joints": [0, -1.9, 1.9, -1.57, -1.57, 0]}"#.replace("[-0.5, 0.5, -0.5, 0.5]", "[-0.502, 0.502, -0.502, 0.502]").as_str());
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let q: Vec<f64> = v["best_view"]["orientation"].as_array().unwrap().iter().map(|c| c.as_f64().unwrap()).collect();
    assert!((q.iter().map(|c| c * c).sum::<f64>() - 1.0).abs() < 1e-12, "normalised: {out}");
    // Nothing to observe, with joints that do not hold that camera: not reachable either.
    assert_eq!(v["status"], "NothingToObserve", "{out}");
    assert_eq!(v["best_view"]["reachable"], false, "joints given that do not hold the camera: {out}");
}

#[test]
fn nbv_rejects_bad_scenes_naming_the_field() {
    let cases = [
        (r#"{"fruits": [], "camera": {"position": [0.3, 0, 0.35], "orientation": [0, 0, 0, 2]}}"#, "camera.orientation"),
        (r#"{"fruits": [], "camera": {"position": [0.3, 0, 0.35], "orientation": [0, 0, 0, 1.006]}}"#, "camera.orientation"),
        (r#"{"fruits": [{"center": [1, 0, 0.4], "radius": 0.04, "seen_occlusion": -5}], "camera": {"position": [0.3, 0, 0.35], "orientation": [-0.5, 0.5, -0.5, 0.5]}}"#, "fruits[0].seen_occlusion"),
        (r#"{"gaussians": [{"mean": [1, 0, 0], "cov": [[1, 0, 0], [0, -1, 0], [0, 0, 1]]}], "fruits": [], "camera": {"position": [0.3, 0, 0.35], "orientation": [-0.5, 0.5, -0.5, 0.5]}}"#, "gaussians[0]"),
        (r#"{"gaussians": [{"mean": [1, 0, 0]}], "fruits": [], "camera": {"position": [0.3, 0, 0.35], "orientation": [-0.5, 0.5, -0.5, 0.5]}}"#, "gaussians[0]"),
        (r#"{"fruits": [{"center": [1, 0, 0], "radius": -1}], "camera": {"position": [0.3, 0, 0.35], "orientation": [-0.5, 0.5, -0.5, 0.5]}}"#, "fruits[0]"),
        (r#"{"fruits": [], "camera": {"position": [0.3, 0, 0.35], "orientation": [-0.5, 0.5, -0.5, 0.5]}, "params": {"model": "magic"}}"#, "nbv.model"),
        (r#"{"fruits": [], "camera": {"position": [0.3, 0, 0.35], "orientation": [-0.5, 0.5, -0.5, 0.5]}, "params": {"no_such": 1}}"#, "params.no_such"),
        (r#"{"fruits": [], "camera": {"position": [5, 0, 0.35], "orientation": [-0.5, 0.5, -0.5, 0.5]}}"#, "camera"),
        (r#"{"fruits": [], "camera": "#, "scene JSON"),
        (r#"{"fruits": [], "camera": {"position": [0.3, 0, 0.35], "orientation": [-0.5, 0.5, -0.5, 0.5], "image": {"width": 1280, "height": 720, "k": [0, 0, 640, 0, 910, 360, 0, 0, 1]}}}"#, "camera.image.k"),
        (r#"{"fruits": [], "camera": {"position": [0.3, 0, 0.35], "orientation": [-0.5, 0.5, -0.5, 0.5], "image": {"width": 0, "height": 720, "k": [910, 0, 640, 0, 910, 360, 0, 0, 1]}}}"#, "camera.image"),
        (r#"{"fruits": [], "camera": {"position": [0.3, 0, 0.35], "orientation": [-0.5, 0.5, -0.5, 0.5], "image": {"width": 1280, "height": 720, "k": [910, 3, 640, 0, 910, 360, 0, 0, 1]}}}"#, "no skew"),
        (r#"{"fruits": [], "camera": {"position": [0.3, 0, 0.35], "orientation": [-0.5, 0.5, -0.5, 0.5], "image": {"width": 1280, "height": 720, "k": [910, 0, 640, 0, 910, 360, 0, 0, 2]}}}"#, "camera.image.k"),
        // A principal point outside the image leaves no field of view on that side.
        (r#"{"fruits": [], "camera": {"position": [0.3, 0, 0.35], "orientation": [-0.5, 0.5, -0.5, 0.5], "image": {"width": 1280, "height": 720, "k": [910, 0, 1300, 0, 910, 360, 0, 0, 1]}}}"#, "principal point"),
        // Standard deviations where the whitened ray overflows (the occlusion came out null).
        (r#"{"gaussians": [{"mean": [0.6, 0, 0.35], "rotation": [0, 0, 0, 1], "scale": [1e-160, 1e-160, 1e-160]}], "fruits": [{"center": [1, 0, 0.35], "radius": 0.04}], "camera": {"position": [0.3, 0, 0.35], "orientation": [-0.5, 0.5, -0.5, 0.5]}}"#, "gaussians[0]: standard deviations"),
        (r#"{"gaussians": [{"mean": [1, 0, 0], "cov": [[1, 0, 0], [0, 0, 0], [0, 0, 1]]}], "fruits": [], "camera": {"position": [0.3, 0, 0.35], "orientation": [-0.5, 0.5, -0.5, 0.5]}}"#, "not positive definite"),
        (r#"{"fruits": [{"center": [1, 0, 0.3], "radius": 0.04, "id": 1}, {"center": [1, 0.2, 0.3], "radius": 0.04}], "camera": {"position": [0.3, 0, 0.35], "orientation": [-0.5, 0.5, -0.5, 0.5]}}"#, "fruits[1]: id 1"),
    ];
    for (input, field) in cases {
        let (ok, _, err) = nbv(input);
        assert!(!ok, "{input} was accepted");
        assert!(err.contains(field), "{input}: the error does not name {field}: {err}");
    }
}

#[test]
fn trial_runs_the_closed_loop_and_reports_json() {
    let out = ff3d().args(["trial", "--trials", "1", "--views", "2", "--oracle-detections", "--coverage-views", "6", "--json", "--png", concat!(env!("CARGO_TARGET_TMPDIR"), "/trial.png")]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // The scene's coverage: per apple the most returns of any sampled scan.
    let c = &v["coverage"]["scenes"][0];
    let max_points: Vec<u64> = c["max_points"].as_array().unwrap().iter().map(|n| n.as_u64().unwrap()).collect();
    assert_eq!(max_points.len(), 9);
    assert!(c["views_reached"].as_u64().unwrap() <= 6);
    let seeable = max_points.iter().filter(|n| **n >= 10).count();
    assert_eq!(c["seeable"].as_u64().unwrap() as usize, seeable);
    assert!((v["coverage"]["seeable_fraction"].as_f64().unwrap() - seeable as f64 / 9.0).abs() < 1e-12);
    let results = v["results"].as_array().unwrap();
    assert_eq!(results.len(), 3, "one result per planner");
    for r in results {
        assert_eq!(r["apples"], 9);
        assert_eq!(r["camera_path"].as_array().unwrap().len(), 2);
        let found = r["found_fraction"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&found));
        // The oracle detects only apples with Lidar points: what it found, some view saw.
        let (n_found, seen) = (r["found"].as_u64().unwrap(), r["seen"].as_u64().unwrap());
        assert!(n_found <= seen && seen <= 9, "found {n_found}, seen {seen}");
        assert!(r["detected"].as_u64().unwrap() <= 9);
        assert!(r["obstacle_gaussians"].as_u64().unwrap() > 100);
        assert_eq!(r["non_finite_detections"], 0);
        assert_eq!(r["points_outside_detector_grid"], 0, "counted as replay counts it");
    }
    // No bar to draw (--json, stderr a pipe): one line per trial on stderr, with its score.
    let stderr = String::from_utf8_lossy(&out.stderr);
    for r in results {
        let line = format!("trial 1/1 (seed {}) {}: ", r["seed"], r["planner"].as_str().unwrap());
        let found = format!("found {}/9,", r["found"]);
        assert!(stderr.lines().any(|l| l.starts_with(&line) && l.contains(&found)), "no '{line}… {found}' line in: {stderr}");
    }
    // The NBV view is a different pose from the initial one.
    let nbv = results.iter().find(|r| r["planner"] == "nbv").unwrap();
    assert_ne!(nbv["camera_path"][0], nbv["camera_path"][1]);
    assert!(std::path::Path::new(concat!(env!("CARGO_TARGET_TMPDIR"), "/trial.png")).exists());
}

#[test]
fn trial_holds_each_view_for_several_scans() {
    let png = concat!(env!("CARGO_TARGET_TMPDIR"), "/trial_scans.png");
    let out = ff3d().args(["trial", "--trials", "1", "--views", "2", "--scans-per-view", "2", "--planners", "sweep", "--oracle-detections", "--json", "--png", png]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["scans_per_view"], 2);
    assert!(v["coverage"].is_null(), "no coverage without --coverage-views");
    let r = &v["results"][0];
    // One camera position per view, however many scans it held.
    assert_eq!(r["camera_path"].as_array().unwrap().len(), 2);
    assert!(r["found"].as_u64().unwrap() <= r["seen"].as_u64().unwrap());
    assert_eq!(r["unconfirmed"], 0, "map.min_observations 1 confirms every candidate");
    // No fruit seen by 100 scans: every apple the map holds is a candidate, none reported.
    let out = ff3d().args(["trial", "--trials", "1", "--views", "2", "--scans-per-view", "2", "--planners", "sweep", "--oracle-detections", "--json", "--png", png, "-p", "map.min_observations:=100"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let strict: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let s = &strict["results"][0];
    assert_eq!(s["found"], 0);
    assert!(s["unconfirmed"].as_u64().unwrap() >= r["found"].as_u64().unwrap() && r["found"].as_u64().unwrap() > 0, "{s} against {r}");
    let bad = ff3d().args(["trial", "--scans-per-view", "0", "--oracle-detections"]).output().unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--scans-per-view"), "{}", String::from_utf8_lossy(&bad.stderr));
    // A scene whose own scan path is shorter than --views: the sweep has no pose for a view
    // (it indexed past the path's end and panicked).
    let scene = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("one_position_scene.json");
    std::fs::write(&scene, r#"{"views": {"positions": [[0.35, 0.0, 0.45]]}}"#).unwrap();
    let short = ff3d().args(["trial", "--trials", "1", "--views", "2", "--planners", "sweep", "--oracle-detections", "--scene", scene.to_str().unwrap(), "--png", png]).output().unwrap();
    let err = String::from_utf8_lossy(&short.stderr);
    assert!(short.status.code() == Some(1) && err.contains("views.positions has 1 positions") && !err.contains("panicked"), "{err}");
}

#[test]
fn a_fallback_to_a_camera_the_given_joints_do_not_hold_is_not_reachable() {
    // The camera 2 m from the base (beyond the UR5's reach), the arm's joints given to plan
    // from: no view is found, and the current camera is returned, which these joints do not
    // hold, so the result must not say it is reachable.
    let scene = r#"{"gaussians": [{"mean": [2.5, 0, 0.4], "rotation": [0, 0, 0, 1], "scale": [0.02, 0.05, 0.05]}],
        "fruits": [{"center": [3.0, 0.0, 0.4], "radius": 0.04}],
        "camera": {"position": [2.0, 0.0, 0.4], "orientation": [-0.5, 0.5, -0.5, 0.5]},
        "joints": [0, -1.9, 1.9, -1.57, -1.57, 0]}"#;
    let (ok, out, err) = nbv(scene);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["status"], "FallbackCurrent", "{v}");
    assert_eq!(v["best_view"]["reachable"], false, "{v}");
}
