//! The `ff3d` binary end to end: synth -> info -> colorize -> info, and damaged input.

mod common;

use std::process::Command;

fn ff3d() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ff3d"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

fn run_json(args: &[&str]) -> serde_json::Value {
    let out = ff3d().args(args).output().unwrap();
    assert!(out.status.success(), "ff3d {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("ff3d {args:?} printed no JSON ({e}): {}", String::from_utf8_lossy(&out.stdout)))
}

#[test]
fn synth_info_colorize_round() {
    let dir = common::test_bag_dir();
    let input = dir.join("cli_synth.mcap");
    let output = dir.join("cli_synth_colored.mcap");
    let st = ff3d().args(["synth", "--out", input.to_str().unwrap(), "--scans", "2", "--width", "320", "--height", "180"]).status().unwrap();
    assert!(st.success());
    let info = run_json(&["info", input.to_str().unwrap(), "--json"]);
    assert_eq!(info["messages"], 9);
    let report = run_json(&["colorize", input.to_str().unwrap(), "--out", output.to_str().unwrap(), "--json"]);
    assert_eq!(report["clouds_colored"], 2);
    assert_eq!(report["extrinsic_from_params"], 0, "the extrinsic comes from /tf_static");
    assert!(report["points"]["occluded"].as_u64().unwrap() > 0);
    let info = run_json(&["info", output.to_str().unwrap(), "--json"]);
    assert_eq!(info["messages"], 11);
    let colored = info["topics"].as_array().unwrap().iter().find(|t| t["topic"] == "/ff3d/colored_points").unwrap();
    assert_eq!(colored["count"], 2);
    assert_eq!(colored["type_name"], "sensor_msgs/msg/PointCloud2");

    // The dump decodes every message.
    let dump = dir.join("cli_synth_colored.jsonl");
    let st = ff3d().args(["info", output.to_str().unwrap(), "--dump", dump.to_str().unwrap()]).output().unwrap();
    assert!(st.status.success());
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&dump).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 11);
    assert!(lines.iter().all(|l| l["error"].is_null() && l["msg"].is_object()));
    let cloud = lines.iter().find(|l| l["topic"] == "/ff3d/colored_points").unwrap();
    assert_eq!(cloud["msg"]["header"]["frame_id"], "base_link");
    assert!(cloud["msg"]["data"]["len"].as_u64().unwrap() > 0);

    // Coloured again: the first run's clouds are kept under /recorded, not mixed in.
    let again = common::scratch_dir("cli-colorize-again").join("twice.mcap");
    let report = run_json(&["colorize", output.to_str().unwrap(), "--out", again.to_str().unwrap(), "--json"]);
    assert_eq!((report["clouds_colored"].as_u64(), report["recorded_outputs"].as_u64()), (Some(2), Some(2)), "{report}");
    let info = run_json(&["info", again.to_str().unwrap(), "--json"]);
    let count = |topic: &str| info["topics"].as_array().unwrap().iter().find(|t| t["topic"] == topic).map(|t| t["count"].clone());
    assert_eq!((count("/ff3d/colored_points"), count("/recorded/ff3d/colored_points")), (Some(2.into()), Some(2.into())), "{info}");
}

#[test]
fn damaged_bag_reports_and_keeps_what_it_could_read() {
    let dir = common::scratch_dir("cli-damaged");
    let input = dir.join("in.mcap");
    assert!(ff3d().args(["synth", "--out", input.to_str().unwrap(), "--scans", "3"]).status().unwrap().success());
    let bytes = std::fs::read(&input).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let out = ff3d().args(["info", cut.to_str().unwrap()]).output().unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("damaged") && stderr.contains("message(s) read before"), "{stderr}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("file order"), "{stdout}");
    let out = ff3d().args(["colorize", cut.to_str().unwrap(), "--out", dir.join("o.mcap").to_str().unwrap(), "--json"]).output().unwrap();
    assert!(!out.status.success());
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(report["clouds_colored"].as_u64().unwrap() >= 1, "scans before the damage are coloured");
    assert!(report["read_error"].is_string());
}

#[test]
fn bad_parameters_and_files_are_clear_errors() {
    let out = ff3d().args(["-p", "colorize.nope:=1", "params"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown parameter 'colorize.nope'"));
    let out = ff3d().args(["info", "/nonexistent/x.mcap"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/x.mcap"));
    let params = run_json(&["params", "--json"]);
    assert_eq!(params["sync.slop_s"], 0.05);
    // play and echo read no parameters: the flags are refused, not silently ignored.
    for args in [&["play", "bags/orchard_demo.mcap", "-p", "topics.lidar:=/x"][..], &["--params-file", "launch_params/ff3d.yaml", "echo", "/ff3d/detections", "--type", "ff3d_msgs/msg/FruitArray"]] {
        let out = ff3d().args(args).output().unwrap();
        assert!(!out.status.success(), "{args:?} ran");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("play and echo take no parameters"), "{args:?}: {err}");
    }
    // Growing a model from a file of another architecture is refused before any training.
    let out = ff3d().args(["train", "--config", "paper", "--init-from", "models/ff3d_compact.safetensors", "--data", "/nonexistent", "--out", "/nonexistent/w.safetensors"]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("a 'compact' model with other settings than 'paper'"), "{err}");
    // A finer decoder start grows a level; a coarser one would drop trained levels: refused.
    let out = ff3d().args(["train", "--config", "compact", "--decoder-from", "2", "--init-from", "models/ff3d_compact.safetensors", "--data", "/nonexistent", "--out", "/nonexistent/w.safetensors"]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("a finer decoder_from may differ"), "{err}");
}

#[test]
fn bench_colorize_reports_json() {
    let v = run_json(&["bench", "colorize", "--points", "20000", "--width", "640", "--height", "360", "--iterations", "3", "--json"]);
    assert_eq!(v["points"], 20000);
    assert!(v["ms_per_frame_median"].as_f64().unwrap() > 0.0 && v["ratio_vs_baseline"].as_f64().unwrap() > 0.0);
}

/// `bench node`: every scan of the demo bag through the pipeline, the baseline the same
/// detector on the same points; one pass, one grid shift, no fits, to keep the test short.
#[test]
fn bench_node_reports_json() {
    let v = run_json(&["bench", "node", "bags/orchard_demo.mcap", "--passes", "1", "--json", "-p", "detect.grid_shifts:=1", "-p", "refine.enabled:=false"]);
    assert_eq!(v["scans"], 3);
    let (total, base) = (v["total_ms"].as_f64().unwrap(), v["detector_only_ms"].as_f64().unwrap());
    assert!(total > 0.0 && base > 0.0 && v["ratio_total_to_detector"].as_f64().unwrap().is_finite(), "{v}");
    for stage in ["decode_ms", "colorize_ms", "detect_ms", "refine_ms", "map_ms", "obstacles_ms", "nbv_ms", "messages_ms"] {
        assert!(v["stages"][stage].as_f64().is_some_and(|x| x >= 0.0), "{stage}: {v}");
    }
}

#[test]
fn a_dataset_records_how_its_clouds_were_coloured() {
    let dir = common::scratch_dir("cli-dataset-colouring");
    let out = ff3d().args(["dataset", "--seeds", "6..7", "--views", "1", "--apple-views", "1", "--out", dir.to_str().unwrap(), "-p", "colorize.depth_tolerance_m:=0.05"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let index: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("index.json")).unwrap()).unwrap();
    let kinds: Vec<&str> = index["scans"].as_array().unwrap().iter().map(|s| s["kind"].as_str().unwrap()).collect();
    assert_eq!(kinds, ["arc", "apple"]);
    let recorded = ff3d::train::data::dataset_colorize(&dir).unwrap().expect("the index records the colouring");
    assert_eq!(recorded["depth_tolerance_m"], 0.05);
    // A file trained on it would be named under the default colouring.
    let provenance = std::collections::BTreeMap::from([(ff3d::params::TRAINING_COLORIZE_KEY.to_string(), recorded.to_string())]);
    assert!(ff3d::params::Params::default().colorize.check_weights(&provenance).is_some());

    // `ff3d eval` on it: its figures as JSON, the chart under out/ of the working directory,
    // not beside the weights (where a model's shipped chart lives).
    let weights = dir.join("w.safetensors");
    std::fs::copy(concat!(env!("CARGO_MANIFEST_DIR"), "/models/ff3d_compact.safetensors"), &weights).unwrap();
    let out = ff3d().current_dir(&dir).args(["eval", "--weights", weights.to_str().unwrap(), "--data", dir.to_str().unwrap(), "--json", "-p", "detect.grid_shifts:=1"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let eval: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(eval["scans"], 2, "{eval}");
    let (gt, tp) = (eval["iou_0.25"]["gt"].as_u64().unwrap(), eval["iou_0.25"]["tp"].as_u64().unwrap());
    assert!(gt > 0 && tp <= gt, "{eval}");
    assert!((0.0..=1.0).contains(&eval["iou_0.25"]["ap"].as_f64().unwrap()), "{eval}");
    assert_eq!(eval["pr_png"], "out/w.pr.png", "{eval}");
    assert!(dir.join("out/w.pr.png").is_file() && !dir.join("w.pr.png").exists());

    // Scans the model finds nothing in (one grey point each): the figures are zeros, not an
    // error, and there is no curve to chart.
    for entry in std::fs::read_dir(dir.join("scans")).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_str().unwrap().to_string();
        if name.ends_with(".hidden.bin") {
            std::fs::write(&path, []).unwrap();
        } else if name.ends_with(".bin") {
            std::fs::write(&path, [0.5f32, 0.0, 0.5, 0.5, 0.5, 0.5].iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>()).unwrap();
        }
    }
    let out = ff3d().current_dir(&dir).args(["eval", "--weights", weights.to_str().unwrap(), "--data", dir.to_str().unwrap(), "--json", "--png", "out/empty.pr.png", "-p", "detect.grid_shifts:=1"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let eval: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!((eval["iou_0.25"]["ap"].as_f64(), eval["iou_0.25"]["tp"].as_u64(), eval["pr_png"].is_null()), (Some(0.0), Some(0), true), "{eval}");
    assert!(err.contains("no precision-recall chart") && !dir.join("out/empty.pr.png").exists(), "{err}");
}

#[test]
fn an_output_that_is_the_input_bag_is_refused_and_the_bag_kept() {
    // Creating the output would truncate the memory-mapped input while it is read (SIGBUS)
    // and destroy the user's bag: refused by file identity, whatever the path.
    let dir = common::scratch_dir("cli-same-file");
    let bag = dir.join("in.mcap");
    std::fs::copy(concat!(env!("CARGO_MANIFEST_DIR"), "/bags/colorize_demo.mcap"), &bag).unwrap();
    let link = dir.join("link.mcap");
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(&bag, &link).unwrap();
    let before = std::fs::read(&bag).unwrap();
    let (b, l) = (bag.to_str().unwrap(), link.to_str().unwrap());
    for args in [&["colorize", b, "--out", l][..], &["replay", b, "--out", b], &["info", b, "--dump", l]] {
        let out = ff3d().args(args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains("is the input bag") && !err.contains("panicked"), "{args:?}: {err}");
        assert!(std::fs::read(&bag).unwrap() == before, "{args:?} changed the input bag");
    }
}

#[test]
fn argument_values_that_would_do_nothing_or_crash_are_refused_naming_the_flag() {
    let dir = common::scratch_dir("cli-bad-values");
    let (d, w) = (dir.to_str().unwrap(), dir.join("w.safetensors"));
    let w = w.to_str().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (&["bench", "colorize", "--width", "0", "--iterations", "1"], "--width"),
        (&["bench", "colorize", "--height", "0", "--iterations", "1"], "--height"),
        (&["synth", "--out", &format!("{d}/s.mcap"), "--width", "0"], "--width"),
        (&["synth", "--out", &format!("{d}/s.mcap"), "--scans", "0"], "--scans"),
        (&["train", "--data", d, "--out", w, "--epochs", "0"], "--epochs"),
        (&["train", "--data", d, "--out", w, "--lr=-0.001"], "--lr"),
        (&["train", "--data", d, "--out", w, "--lr", "NaN"], "--lr"),
        (&["train", "--data", d, "--out", w, "--batch", "0"], "--batch"),
        (&["bench", "detect", "--iterations", "0"], "--iterations"),
        (&["bench", "node", "--passes", "0"], "--passes"),
        (&["dataset", "--seeds", "0..1", "--views", "0", "--apple-views", "0", "--out", d], "--views"),
        (&["colorize-eval", "--views", "0"], "--views"),
        (&["info", "bags/colorize_demo.mcap", "--json", "--dump", "-"], "--dump"),
    ];
    for (args, flag) in cases {
        let out = ff3d().args(*args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains(flag) && !err.contains("panicked"), "{args:?}: {err}");
    }
    assert!(!std::path::Path::new(w).exists() && !dir.join("s.mcap").exists(), "nothing written");
}

/// A run stopped after an epoch and resumed ends with the weights of the run that was not
/// stopped: the shuffles and augmentations are drawn again and AdamW's moments come from the
/// state saved beside the checkpoint. Without that state the resume says so and differs; a
/// training set changed since is refused.
#[test]
fn a_resumed_training_run_ends_with_the_weights_of_the_one_not_stopped() {
    use ff3d::model::weights::Weights;
    let dir = common::scratch_dir("cli-exact-resume");
    let d = dir.to_str().unwrap();
    // Two scans: two steps an epoch, so the resumed run's shuffle matters too.
    let out = ff3d().args(["dataset", "--seeds", "6..8", "--views", "1", "--out", d]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let train = |w: &std::path::Path, epochs: &str, resume: bool| {
        let mut args = vec!["train", "--data", d, "--out", w.to_str().unwrap(), "--epochs", epochs, "--batch", "1", "--lr", "0.002"];
        if resume {
            args.push("--resume");
        }
        ff3d().args(args).output().unwrap()
    };
    // `stopped` in a folder not there yet: training makes it.
    let (whole, stopped, bare) = (dir.join("whole.safetensors"), dir.join("new").join("stopped.safetensors"), dir.join("bare.safetensors"));
    assert!(train(&whole, "2", false).status.success());
    let out = train(&stopped, "1", false);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let state = dir.join("new").join("stopped.optimizer.safetensors");
    assert!(state.exists());
    std::fs::copy(&stopped, &bare).unwrap();
    // As a run stopped after the checkpoint was renamed and before its state was leaves it.
    std::fs::rename(&state, dir.join("new").join("stopped.optimizer.safetensors.tmp")).unwrap();
    let out = train(&stopped, "2", true);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && err.contains("AdamW's moments and step count (2) from") && err.contains(".optimizer.safetensors.tmp"), "{err}");
    assert!(state.exists());
    let tensors = |p: &std::path::Path| Weights::load(p).unwrap().tensors;
    let (a, b) = (tensors(&whole), tensors(&stopped));
    assert_eq!(a.len(), b.len());
    for (name, t) in &a {
        assert!(t.data == b[name].data, "{name} differs after the resume");
    }
    // The epoch-1 checkpoint without its optimiser state: the moments restart, said so.
    let out = train(&bare, "2", true);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && err.contains("no optimiser state beside the checkpoint") && err.contains("restart from zero"), "{err}");
    assert!(tensors(&bare).iter().any(|(name, t)| t.data != a[name].data), "moments from zero took the same steps");
    // One box moved by a millimetre: the same number of scans, another set.
    let name = ff3d::train::data::list_scans(&dir).unwrap().remove(0);
    let label_path = dir.join("scans").join(format!("{name}.json"));
    let mut label: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&label_path).unwrap()).unwrap();
    let x = label["boxes"][0]["center"][0].as_f64().unwrap();
    label["boxes"][0]["center"][0] = (x + 0.001).into();
    std::fs::write(&label_path, label.to_string()).unwrap();
    let out = train(&stopped, "3", true);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("other contents"), "{err}");
}

#[test]
fn your_own_labels_are_read_as_the_readme_says_and_resume_keeps_its_recipe() {
    use ff3d::model::ModelConfig;
    use ff3d::train::data::{list_scans, load_scan};
    let dir = common::scratch_dir("cli-own-labels");
    let d = dir.to_str().unwrap();
    let out = ff3d().args(["dataset", "--seeds", "6..7", "--views", "1", "--out", d]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let index: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("index.json")).unwrap()).unwrap();
    assert_eq!((index["complete"].as_bool(), index["seeds_done"].clone()), (Some(true), serde_json::json!([6, 7])));
    let name = list_scans(&dir).unwrap().remove(0);
    let label_path = dir.join("scans").join(format!("{name}.json"));
    let original: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&label_path).unwrap()).unwrap();
    let config = ModelConfig::compact();
    let loaded = load_scan(&dir, &name, &config).unwrap();
    assert_eq!(loaded.label_points_differ, 0);
    let boxes = original["boxes"].as_array().unwrap();
    assert!(!boxes.is_empty());
    for (b, g) in boxes.iter().zip(&loaded.boxes) {
        // The points counted as loaded are the dataset's count.
        assert_eq!(g.num_points as u64, b["num_points"].as_u64().unwrap());
    }

    // Labels as a user converts them: no occlusion, no num_points. With the camera the
    // occlusion is the paper's voxel estimate (what `ff3d dataset` records beside the truth);
    // the point counts come from the points.
    let mut own = original.clone();
    for b in own["boxes"].as_array_mut().unwrap() {
        let b = b.as_object_mut().unwrap();
        b.remove("occlusion");
        b.insert("num_points".into(), 3.into());
    }
    std::fs::write(&label_path, own.to_string()).unwrap();
    let s = load_scan(&dir, &name, &config).unwrap();
    assert_eq!((s.occlusion_estimated, s.occlusion_unknown, s.label_points_differ), (boxes.len(), 0, boxes.len()));
    for ((b, g), l) in boxes.iter().zip(&s.boxes).zip(&loaded.boxes) {
        match b["occlusion_voxel_estimate"].as_f64() {
            Some(e) => assert!((g.occlusion - e).abs() < 1e-12, "{} {e}", g.occlusion),
            None => assert!(g.occlusion.is_nan()),
        }
        assert_eq!(g.num_points, l.num_points);
    }
    // Without the camera there is nothing to estimate from: training with the occlusion loss
    // is refused, naming the way out.
    own.as_object_mut().unwrap().remove("camera");
    std::fs::write(&label_path, own.to_string()).unwrap();
    let s = load_scan(&dir, &name, &config).unwrap();
    assert_eq!(s.occlusion_unknown, boxes.len());
    let w = dir.join("w.safetensors");
    let ws = w.to_str().unwrap();
    let out = ff3d().args(["train", "--data", d, "--out", ws, "--epochs", "1", "--batch", "1"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("no occlusion label") && err.contains("--no-occlusion"), "{err}");

    // --resume goes on with the checkpoint's recipe: a flag left out is refused by name.
    let first = ["train", "--data", d, "--out", ws, "--epochs", "1", "--batch", "1", "--no-occlusion", "--centerness-target", "iou", "--lr", "0.0005"];
    let out = ff3d().args(first).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = ff3d().args(["train", "--data", d, "--out", ws, "--epochs", "2", "--batch", "1", "--resume"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--centerness-target") && err.contains("--no-occlusion") && err.contains("--lr"), "{err}");
    let mut again = first.to_vec();
    again[6] = "2";
    again.push("--resume");
    let out = ff3d().args(&again).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let weights = ff3d::model::weights::Weights::load(&w).unwrap();
    assert_eq!((weights.provenance["epochs_done"].as_str(), weights.provenance["centerness_target"].as_str(), weights.provenance["occlusion_loss"].as_str()), ("2", "iou", "false"));
    // No validation set: no validation figures (null), not an AP of 0.
    let history: serde_json::Value = serde_json::from_str(&weights.provenance["history"]).unwrap();
    assert!(history[0]["val_ap25"].is_null(), "{history}");

    // A scan listed twice would be trained and scored twice.
    let mut index = index.clone();
    let first_scan = index["scans"][0].clone();
    index["scans"].as_array_mut().unwrap().push(first_scan);
    std::fs::write(dir.join("index.json"), index.to_string()).unwrap();
    assert!(list_scans(&dir).unwrap_err().contains("listed twice"));
}

#[test]
fn a_model_of_two_classes_trains_from_labels_that_name_them_and_is_scored_class_by_class() {
    use ff3d::train::data::list_scans;
    let dir = common::scratch_dir("cli-two-classes");
    let d = dir.to_str().unwrap();
    let out = ff3d().args(["dataset", "--seeds", "6..7", "--views", "1", "--out", d]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // Every second fruit relabelled a pear, as a user's own labels would name it.
    let (mut apples, mut pears) = (0u64, 0u64);
    for name in list_scans(&dir).unwrap() {
        let path = dir.join("scans").join(format!("{name}.json"));
        let mut label: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        for (i, b) in label["boxes"].as_array_mut().unwrap().iter_mut().enumerate() {
            let seen = u64::from(b["num_points"].as_u64().unwrap() >= 10);
            if i % 2 == 1 {
                b["class"] = "pear".into();
                pears += seen;
            } else {
                apples += seen;
            }
        }
        std::fs::write(&path, label.to_string()).unwrap();
    }
    assert!(apples > 0 && pears > 0);
    let w = dir.join("w.safetensors");
    let ws = w.to_str().unwrap();
    // The default model knows apples only: the label's class is named.
    let out = ff3d().args(["train", "--data", d, "--out", ws, "--epochs", "1", "--batch", "1"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("unknown class 'pear'"), "{err}");
    let out = ff3d().args(["train", "--data", d, "--out", ws, "--epochs", "1", "--batch", "1", "--classes", "apple,apple"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("named twice"), "{err}");
    let out = ff3d().args(["train", "--data", d, "--out", ws, "--epochs", "1", "--batch", "1", "--classes", "apple,pear"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let weights = ff3d::model::weights::Weights::load(&w).unwrap();
    assert_eq!(weights.config.classes, ["apple", "pear"]);
    // A resume keeps the checkpoint's classes; another list is refused.
    let out = ff3d().args(["train", "--data", d, "--out", ws, "--epochs", "2", "--batch", "1", "--classes", "pear,apple", "--resume"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("not the 'compact' model asked for"), "{err}");
    // Scored class by class: each class's fruits are its own, and they add up to the whole.
    let eval = run_json(&["eval", "--weights", ws, "--data", d, "--png", dir.join("pr.png").to_str().unwrap(), "--json"]);
    for iou in ["iou_0.25", "iou_0.5"] {
        let classes = eval[iou]["classes"].as_array().unwrap();
        let named: Vec<(&str, u64)> = classes.iter().map(|c| (c["class"].as_str().unwrap(), c["gt"].as_u64().unwrap())).collect();
        assert_eq!(named, [("apple", apples), ("pear", pears)], "{eval}");
        let tp: u64 = classes.iter().map(|c| c["tp"].as_u64().unwrap()).sum();
        assert_eq!((eval[iou]["gt"].as_u64(), eval[iou]["tp"].as_u64()), (Some(apples + pears), Some(tp)), "{eval}");
        let mean = classes.iter().map(|c| c["ap"].as_f64().unwrap()).sum::<f64>() / 2.0;
        assert!((eval[iou]["ap"].as_f64().unwrap() - mean).abs() < 1e-12, "{eval}");
    }
}
