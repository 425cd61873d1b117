//! Parameters: the shipped YAML, overrides and errors.

use std::path::Path;

use ff3d::params::{ParamError, ParamValue, Params, CLOSED_RANGES};

const YAML: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/launch_params/ff3d.yaml");

#[test]
fn shipped_yaml_documents_every_parameter_with_the_code_defaults() {
    let mut from_file = Params::default();
    from_file.apply_file(Path::new(YAML), "ff3d").unwrap();
    assert_eq!(from_file, Params::default(), "launch_params/ff3d.yaml and the code defaults differ");
    let text = std::fs::read_to_string(YAML).unwrap();
    for e in Params::default().entries() {
        let leaf = e.name.rsplit('.').next().unwrap();
        let line = text.lines().find(|l| l.trim_start().starts_with(&format!("{leaf}:"))).unwrap_or_else(|| panic!("{} missing", e.name));
        assert!(line.contains('#'), "{} has no comment in the YAML", e.name);
    }
}

#[test]
fn overrides_and_type_errors_name_the_key() {
    let mut p = Params::default();
    p.apply_overrides(&["sync.slop_s:=0.1", "colorize.zbuffer_cell_px:=4", "extrinsic.translation:=[0.1, 0, -0.05]", "topics.lidar:=/points"]).unwrap();
    assert_eq!(p.sync.slop_s, 0.1);
    assert_eq!(p.colorize.zbuffer_cell_px, 4);
    assert_eq!(p.extrinsic.translation, vec![0.1, 0.0, -0.05]);
    assert_eq!(p.topics.lidar, "/points");
    assert_eq!(p.apply_overrides(&["nope.key:=1"]), Err(ParamError::Unknown("nope.key".into())));
    let e = p.apply_overrides(&["sync.slop_s:=fast"]).unwrap_err();
    assert!(matches!(&e, ParamError::WrongType { key, .. } if key == "sync.slop_s"), "{e}");
    assert!(e.to_string().contains("sync.slop_s"));
    assert!(matches!(p.apply_overrides(&["colorize.zbuffer_cell_px:=-3"]), Err(ParamError::WrongType { .. })));
    assert!(matches!(p.apply_overrides(&["sync.slop_s=1"]), Err(ParamError::BadOverride(_))));
    assert_eq!(p.set("sync.require_pose", &ParamValue::Bool(true)), Ok(()));
    // ROS 2's own use_sim_time (a launch file passes it to every node) is taken, as a bool,
    // and is not one of ff3d's parameters.
    p.apply_overrides(&["use_sim_time:=true"]).unwrap();
    assert!(p.use_sim_time);
    assert!(matches!(p.apply_overrides(&["use_sim_time:=1"]), Err(ParamError::WrongType { key, .. }) if key == "use_sim_time"));
    assert!(p.entries().iter().all(|e| e.name != "use_sim_time"));
}

/// Each closed range (shared by `validate` and the parameter descriptors) is what `validate`
/// enforces: its ends accepted, a value just beyond either refused naming the parameter.
#[test]
fn closed_ranges_are_the_ones_validate_enforces() {
    let defaults: std::collections::HashMap<String, ParamValue> = Params::default().entries().into_iter().map(|e| (e.name, e.value)).collect();
    assert!(!CLOSED_RANGES.is_empty());
    for &(name, lo, hi) in CLOSED_RANGES {
        let default = defaults.get(name).unwrap_or_else(|| panic!("{name} is not a parameter"));
        let value = |v: f64| match default {
            ParamValue::Integer(_) => ParamValue::Integer(v as i64),
            ParamValue::Double(_) => ParamValue::Double(v),
            other => panic!("{name} is a {}, not a number", other.type_name()),
        };
        let step = if matches!(default, ParamValue::Integer(_)) { 1.0 } else { 1e-6 * (hi - lo) };
        assert!(lo < hi && (lo..=hi).contains(&default.as_number().unwrap()), "{name}: default outside {lo}..{hi}");
        for (v, ok) in [(lo, true), (hi, true), (lo - step, false), (hi + step, false), (f64::NAN, false)] {
            if v.is_nan() && matches!(default, ParamValue::Integer(_)) {
                continue;
            }
            let mut p = Params::default();
            if p.set(name, &value(v)).is_err() {
                assert!(!ok, "{name} = {v} refused by its type");
                continue;
            }
            match p.validate() {
                Ok(()) => assert!(ok, "{name} = {v} accepted outside {lo}..{hi}"),
                Err(e) => assert!(!ok && e.to_string().contains(name), "{name} = {v}: {e}"),
            }
        }
    }
}

#[test]
fn validation_catches_values_a_type_allows() {
    let bad = |o: &str| {
        let mut p = Params::default();
        p.apply_overrides(&[o]).unwrap();
        p.validate().unwrap_err().to_string()
    };
    assert!(bad("extrinsic.rotation:=[0, 0, 0, 0]").contains("extrinsic.rotation"));
    assert!(bad("extrinsic.translation:=[1, 2]").contains("extrinsic.translation"));
    assert!(bad("extrinsic.source:=guess").contains("extrinsic.source"));
    assert!(bad("colorize.zbuffer_cell_px:=0").contains("zbuffer_cell_px"));
    assert!(bad("sync.slop_s:=-1").contains("sync.slop_s"));
    assert!(bad("detect.grid_shifts:=3").contains("detect.grid_shifts"));
    assert!(bad("detect.accumulate_scans:=0").contains("detect.accumulate_scans"));
    assert!(bad("detect.accumulate_scans:=101").contains("detect.accumulate_scans"));
    assert!(bad("detect.window_timeout_s:=0").contains("detect.window_timeout_s"));
    assert!(bad("detect.window_timeout_s:=-1").contains("detect.window_timeout_s"));
    assert!(bad("refine.min_visible:=1.5").contains("refine.min_visible"));
    assert!(bad("refine.min_saturation:=-0.1").contains("refine.min_saturation"));
    assert!(bad("refine.uncoloured_fruit_prior:=1.5").contains("refine.uncoloured_fruit_prior"));
    assert!(bad("refine.range_noise_m:=0").contains("refine.range_noise_m"));
    assert!(bad("refine.max_diameter_change_m:=-0.01").contains("refine.max_diameter_change_m"));
    assert!(bad("map.refined_weight:=-1").contains("map.refined_weight"));
    assert!(bad("map.min_observations:=0").contains("map.min_observations"));
    // Values that would panic a Duration or allocate terabytes.
    assert!(bad("node.log_interval_s:=1e300").contains("node.log_interval_s"));
    assert!(bad("node.diagnostics_period_s:=1e19").contains("node.diagnostics_period_s"));
    assert!(bad("nbv.starts:=4000000000").contains("nbv.starts"));
    assert!(bad("nbv.iterations:=1000000").contains("nbv.iterations"));
    assert!(bad("node.namespace:=left").contains("node.namespace"));
    let e = bad("nbv.min_target_distance_m:=1.2");
    assert!(e.contains("nbv.view_distance_m") && e.contains("nbv.min_target_distance_m (1.2)"), "{e}");
    let mut p = Params::default();
    p.apply_overrides(&["nbv.min_target_distance_m:=1.1"]).unwrap();
    p.validate().unwrap();
}

#[test]
fn ros2_params_file_forms() {
    let dir = std::env::temp_dir().join(format!("ff3d-params-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let mut p = Params::default();
    let ns = write("ns.yaml", "/robot:\n  ff3d:\n    ros__parameters:\n      sync:\n        slop_s: 0.2\n/**:\n  ros__parameters:\n    frames:\n      base: world\n");
    p.apply_file(&ns, "ff3d").unwrap();
    assert_eq!((p.sync.slop_s, p.frames.base.as_str()), (0.2, "world"));
    // One file for two arms: a node given a namespace takes its own block (as rcl matches
    // fully qualified names, `*` one name, `**` any), a bare name every block of that name.
    let arms = write("arms.yaml", "/left/ff3d:\n  ros__parameters:\n    detect:\n      score_threshold: 0.3\n/right/ff3d:\n  ros__parameters:\n    detect:\n      score_threshold: 0.5\n/left/**:\n  ros__parameters:\n    sync:\n      slop_s: 0.07\n/*/ff3d:\n  ros__parameters:\n    frames:\n      base: arm_base\n");
    for (node, score, slop) in [("/left/ff3d", 0.3, 0.07), ("/right/ff3d", 0.5, 0.05), ("ff3d", 0.5, 0.05)] {
        let mut q = Params::default();
        q.apply_file(&arms, node).unwrap();
        assert_eq!((q.detect.score_threshold, q.sync.slop_s, q.frames.base.as_str()), (score, slop, "arm_base"), "{node}");
    }
    let mut q = Params::default();
    assert!(q.apply_file(&arms, "/ff3d").is_err(), "no block names the root namespace's ff3d");
    // Keys from the root name the root namespace's node only ('/ff3d', '/*'); 'ff3d' any.
    let root = write("root.yaml", "/ff3d:\n  ros__parameters:\n    detect:\n      score_threshold: 0.4\n/*:\n  ros__parameters:\n    sync:\n      slop_s: 0.09\nff3d:\n  ros__parameters:\n    frames:\n      base: any_base\n");
    for (node, score, slop) in [("/ff3d", 0.4, 0.09), ("/left/ff3d", 0.2, 0.05), ("ff3d", 0.4, 0.09)] {
        let mut q = Params::default();
        q.apply_file(&root, node).unwrap();
        assert_eq!((q.detect.score_threshold, q.sync.slop_s, q.frames.base.as_str()), (score, slop, "any_base"), "{node}");
    }
    let other = write("other.yaml", "other_node:\n  ros__parameters:\n    x: 1\n");
    assert!(p.apply_file(&other, "ff3d").unwrap_err().to_string().contains("no 'ros__parameters' block"));
    let unknown = write("unknown.yaml", "ff3d:\n  ros__parameters:\n    colorize:\n      zbuffer_px: 3\n");
    assert_eq!(p.apply_file(&unknown, "ff3d"), Err(ParamError::Unknown("colorize.zbuffer_px".into())));
    let broken = write("broken.yaml", "ff3d: [unclosed\n");
    assert!(p.apply_file(&broken, "ff3d").unwrap_err().to_string().contains("not valid YAML"));
    let mixed = write("mixed.yaml", "ff3d:\n  ros__parameters:\n    extrinsic:\n      translation: [1, a, 2]\n");
    assert!(p.apply_file(&mixed, "ff3d").unwrap_err().to_string().contains("extrinsic.translation"));
    // Nested lists and maps nested without end: errors, not a stack overflow.
    let nested = write("nested.yaml", "ff3d:\n  ros__parameters:\n    extrinsic:\n      translation: [[1, 2], 3]\n");
    let e = p.apply_file(&nested, "ff3d").unwrap_err().to_string();
    assert!(e.contains("extrinsic.translation") && e.contains("not lists or maps"), "{e}");
    let list_in_list = format!("ff3d:\n  ros__parameters:\n    sync:\n      slop_s:\n        {}1\n", "- ".repeat(20));
    let e = p.apply_file(&write("list_in_list.yaml", &list_in_list), "ff3d").unwrap_err().to_string();
    assert!(e.contains("sync.slop_s") && e.contains("not lists or maps"), "{e}");
    // 60 000 levels overflowed the stack in the YAML loader before the depth check.
    let deep_list = format!("ff3d:\n  ros__parameters:\n    sync:\n      slop_s:\n        {}1\n", "- ".repeat(60_000));
    let e = p.apply_file(&write("deep_list.yaml", &deep_list), "ff3d").unwrap_err().to_string();
    assert!(e.contains("nested more than 64"), "{e}");
    let deep_map: String = (0..100).map(|i| format!("{}k{i}:\n", " ".repeat(4 + i))).collect();
    let e = p.apply_file(&write("deep_map.yaml", &format!("ff3d:\n  ros__parameters:\n{deep_map}{}x: 1\n", " ".repeat(104))), "ff3d").unwrap_err().to_string();
    assert!(e.contains("nested more than 64"), "{e}");
    // Aliases copy their anchor at each use: a chain of them grows without bound.
    let alias = write("alias.yaml", "ff3d:\n  ros__parameters:\n    extrinsic:\n      translation: &t [0.1, 0, 0]\n    other: *t\n");
    let e = p.apply_file(&alias, "ff3d").unwrap_err().to_string();
    assert!(e.contains("aliases") && e.contains("line 5"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_weight_file_trained_on_another_colouring_is_named_with_the_setting() {
    let mut trained = Params::default();
    trained.apply_overrides(&["colorize.depth_tolerance_m:=0.05"]).unwrap();
    let provenance = |v: &serde_json::Value| std::collections::BTreeMap::from([(ff3d::params::TRAINING_COLORIZE_KEY.to_string(), v.to_string())]);
    let now = Params::default();
    let w = now.colorize.check_weights(&provenance(&trained.colorize.record())).expect("0.05 against the default 0.08");
    assert!(w.contains("colorize.depth_tolerance_m 0.05 (this run: 0.08)"), "{w}");
    assert!(!w.contains("zbuffer_cell_px"), "only what differs: {w}");
    assert_eq!(now.colorize.check_weights(&provenance(&now.colorize.record())), None);
    // Files from before the record say nothing, and nothing is claimed for them.
    assert_eq!(now.colorize.check_weights(&Default::default()), None);
}
