//! The detector on the CPU executor: weights, forward, losses, a short training run.

mod common;

use ff3d::infer::cpu::CpuModel;
use ff3d::model::weights::Weights;
use ff3d::model::{build_graph, ModelConfig};
use ff3d::params::Params;
use ff3d::sim::scenario::Session;
use ff3d::train::data::{GtBox, Scan};
use ff3d::train::trainer::{batch_step, scan_loss_of, TrainOptions};

/// A small simulated scan in the training format's terms.
fn sim_scan(seed: u64) -> Scan {
    let s = Session::new(&common::small_sim_config(40_000), seed).unwrap();
    let v = &s.run_scan_path(1, |_| {}).unwrap()[0];
    let (colored, _) = ff3d::sim::output::colorize_view(&s, v, &Params::default());
    Scan {
        name: format!("seed{seed}"),
        xyz: colored.xyz.clone(),
        rgb: colored.rgb.iter().map(|c| c.map(|v| v as f32 / 255.0)).collect(),
        boxes: v.truth.iter().filter(|t| t.lidar_points > 0).map(|t| GtBox { center: t.centre_camera, size: [t.diameter; 3], class: 0, occlusion: t.occlusion, num_points: t.lidar_points }).collect(),
        left_out: 0,
        occlusion_estimated: 0,
        occlusion_unknown: 0,
        label_points_differ: 0,
    }
}

#[test]
fn weight_files_round_trip_and_wrong_files_name_the_tensor() {
    let dir = common::scratch_dir("weights");
    let model = CpuModel::new(&ModelConfig::compact(), 1).unwrap();
    let w = model.to_weights(Default::default()).unwrap();
    let p = dir.join("m.safetensors");
    w.save(&p).unwrap();
    let back = Weights::load(&p).unwrap();
    assert_eq!(back.tensors, w.tensors);
    assert_eq!(back.config, ModelConfig::compact());
    // A tensor missing, a wrong shape, a stranger, a non-weight file.
    let mut missing = w.clone();
    missing.tensors.remove("head.reg.weight");
    missing.save(&p).unwrap();
    let e = Weights::load(&p).unwrap_err().to_string();
    assert!(e.contains("'head.reg.weight' is missing"), "{e}");
    let mut shape = w.clone();
    shape.tensors.get_mut("stem.conv.weight").unwrap().shape = vec![27, 3, 8];
    shape.tensors.get_mut("stem.conv.weight").unwrap().data.truncate(27 * 3 * 8);
    shape.save(&p).unwrap();
    let e = Weights::load(&p).unwrap_err().to_string();
    assert!(e.contains("'stem.conv.weight' has shape [27, 3, 8]"), "{e}");
    let mut wrong_config = w.clone();
    wrong_config.config = ModelConfig::paper();
    wrong_config.save(&p).unwrap();
    assert!(Weights::load(&p).is_err());
    // A model trained with the hidden points says so in its file; a colour outside 0..1 is refused.
    let mut hidden = w.clone();
    hidden.config.hidden_points_rgb = Some(ff3d::model::config::HIDDEN_POINT_RGB);
    hidden.save(&p).unwrap();
    assert_eq!(Weights::load(&p).unwrap().config.hidden_points_rgb, Some([0.0, 0.0, 1.0]));
    hidden.config.hidden_points_rgb = Some([0.0, 0.0, 2.0]);
    hidden.save(&p).unwrap();
    let e = Weights::load(&p).unwrap_err().to_string();
    assert!(e.contains("hidden_points_rgb"), "{e}");
    // A negative batch-norm variance would make every feature NaN and the detector find
    // nothing, silently.
    let mut negative = w.clone();
    let var = negative.tensors.keys().find(|k| k.ends_with("running_var")).unwrap().clone();
    negative.tensors.get_mut(&var).unwrap().data[0] = -1.0;
    negative.save(&p).unwrap();
    let e = Weights::load(&p).unwrap_err().to_string();
    assert!(e.contains(&var) && e.contains("negative variance"), "{e}");
    std::fs::write(&p, b"not a model").unwrap();
    assert!(Weights::load(&p).unwrap_err().to_string().contains("not a safetensors file"));
    // Configs no model has, as a corrupt or crafted file carries them: a clear error at load,
    // not a wrapped sum, a capacity overflow or billions of graph nodes.
    let crafted: [(fn(&mut ModelConfig), &str); 5] = [
        (|c| c.head_levels = usize::MAX, "head_levels"),
        (|c| c.stage_blocks[0] = 4_000_000_000, "blocks"),
        (|c| c.decoder_blocks = 1 << 40, "blocks"),
        (|c| (c.stage_channels, c.stage_blocks) = (vec![8; 40], vec![1; 40]), "40 stages"),
        (|c| c.voxel_size = 5.0, "voxel_size"),
    ];
    for (change, says) in crafted {
        let mut bad = w.clone();
        change(&mut bad.config);
        bad.save(&p).unwrap();
        let e = Weights::load(&p).unwrap_err().to_string();
        assert!(e.contains(says), "{says}: {e}");
    }
    // Every weight of the graph has a documented name.
    for (name, _) in build_graph(&ModelConfig::paper()).unwrap().weights() {
        assert!(name.starts_with("stem.") || name.starts_with("stages.") || name.starts_with("decoder.") || name.starts_with("head."), "{name}");
    }
}

#[test]
fn few_training_steps_drive_the_loss_down_tenfold() {
    let scan = sim_scan(3);
    assert!(scan.boxes.len() >= 3);
    let model = CpuModel::new(&ModelConfig::compact(), 0).unwrap();
    let opts = TrainOptions { lr: 3e-3, weight_decay: 0.0, ..Default::default() };
    let vars = model.trainable();
    let mut opt = candle_nn::AdamW::new(vars, candle_nn::ParamsAdamW { lr: opts.lr, weight_decay: 0.0, ..Default::default() }).unwrap();
    use candle_nn::Optimizer;
    let mut first = None;
    let mut last = 0.0;
    let started = std::time::Instant::now();
    for step in 0..200 {
        let (v, terms, grads) = batch_step(&model, std::slice::from_ref(&scan), &opts).unwrap();
        if step % 10 == 0 {
            eprintln!("step {step}: {v:.4} {terms:?}, {:.1} s", started.elapsed().as_secs_f64());
        }
        first.get_or_insert(v);
        last = v;
        opt.step(&grads).unwrap();
        if v < first.unwrap() / 10.0 {
            break;
        }
    }
    eprintln!("loss {:.4} -> {last:.4} in {:.1} s", first.unwrap(), started.elapsed().as_secs_f64());
    assert!(last < first.unwrap() / 10.0, "loss {} -> {last}", first.unwrap());
}

#[test]
fn a_batch_run_in_parallel_equals_the_serial_loss_gradients_and_running_statistics() {
    let scans = [sim_scan(3), sim_scan(4)];
    let opts = TrainOptions::default();
    let parallel = CpuModel::new(&ModelConfig::compact(), 0).unwrap();
    let serial = CpuModel::new(&ModelConfig::compact(), 0).unwrap();
    let (value, _, grads) = batch_step(&parallel, &scans, &opts).unwrap();
    // The serial reference: one graph, the mean of the two losses, one backward pass, the
    // statistics folded in batch order.
    let mut total: Option<candle_core::Tensor> = None;
    for scan in &scans {
        let (loss, _, bn) = scan_loss_of(&serial, scan, &opts).unwrap();
        serial.update_running(&bn).unwrap();
        let loss = (loss / 2.0).unwrap();
        total = Some(match total {
            None => loss,
            Some(t) => (t + loss).unwrap(),
        });
    }
    let total = total.unwrap();
    let expected = total.to_scalar::<f32>().unwrap() as f64;
    assert!((value - expected).abs() <= 1e-5 * expected.abs(), "{value} vs {expected}");
    let reference = total.backward().unwrap();
    let mut compared = 0;
    for (name, var) in &serial.vars {
        let want = match reference.get(var.as_tensor()) {
            Some(g) => g.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            None => continue,
        };
        let got = grads.get(parallel.vars[name].as_tensor()).unwrap_or_else(|| panic!("no gradient for {name}")).flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let scale = want.iter().fold(1e-6f32, |m, x| m.max(x.abs()));
        let worst = want.iter().zip(&got).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(worst <= 1e-4 * scale, "{name}: gradient differs by {worst} (largest {scale})");
        compared += 1;
    }
    assert!(compared > 50, "only {compared} gradients compared");
    let (a, b) = (parallel.to_weights(Default::default()).unwrap(), serial.to_weights(Default::default()).unwrap());
    for (name, t) in &a.tensors {
        if name.contains("running_") {
            assert_eq!(t.data, b.tensors[name].data, "{name}");
        }
    }
}

#[test]
fn paper_config_runs_with_heads_at_8_and_16_cm() {
    let scan = sim_scan(4);
    let model = CpuModel::new(&ModelConfig::paper(), 0).unwrap();
    let n = scan.xyz.len().min(8000);
    let voxels = ff3d::sparse::voxelize(&scan.xyz[..n], &scan.rgb[..n], 0.01);
    let heads = model.forward(&voxels, false).unwrap();
    assert_eq!(heads.iter().map(|h| h.stride).collect::<Vec<_>>(), vec![8, 16]);
    assert_eq!(ModelConfig::paper().head_strides(), vec![8, 16]);
    assert_eq!(ModelConfig::compact().head_strides(), vec![4, 8]);
    for h in &heads {
        assert_eq!(h.reg.dims(), &[h.coords.len(), 6]);
        assert!(h.coords.iter().all(|c| c.iter().all(|v| v % h.stride == 0)));
    }
}

#[test]
fn decoder_blocks_start_as_the_identity_when_grown_from_a_trained_file() {
    let base = CpuModel::new(&ModelConfig::compact(), 1).unwrap().to_weights(Default::default()).unwrap();
    let deeper = ModelConfig { decoder_blocks: 1, ..ModelConfig::compact() };
    let fresh = CpuModel::new(&deeper, 2).unwrap().to_weights(Default::default()).unwrap();
    let (grown, copied, new) = ff3d::model::weights::init_from(fresh, &base);
    assert_eq!(copied, base.tensors.len(), "every tensor of the base file is reused");
    // Two levels x (2 convs + 2 BNs x 4 tensors) = 20 new tensors, all in the blocks.
    assert_eq!(new.len(), 20, "{new:?}");
    assert!(new.iter().all(|n| n.contains(".block0.")), "{new:?}");
    let scan = sim_scan(5);
    let voxels = ff3d::sparse::voxelize(&scan.xyz, &scan.rgb, 0.01);
    let outputs = |w: &Weights| {
        let heads = CpuModel::from_weights(w).unwrap().forward(&voxels, false).unwrap();
        heads.iter().map(|h| h.reg.flatten_all().unwrap().to_vec1::<f32>().unwrap()).collect::<Vec<_>>()
    };
    let (a, b) = (outputs(&base), outputs(&grown));
    let max_diff = a.iter().flatten().zip(b.iter().flatten()).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
    assert_eq!(a.iter().map(Vec::len).collect::<Vec<_>>(), b.iter().map(Vec::len).collect::<Vec<_>>());
    assert!(max_diff <= 1e-6, "a zero-scale block changed the head by {max_diff}");
    // And a block that is not at zero does change it (the block is in the path).
    let mut moved = grown.clone();
    for (name, t) in moved.tensors.iter_mut() {
        if ff3d::model::graph::is_zero_init(name) {
            t.data.iter_mut().for_each(|v| *v = 0.5);
        }
    }
    let c = outputs(&moved);
    let moved_diff = a.iter().flatten().zip(c.iter().flatten()).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
    assert!(moved_diff > 1e-3, "a non-zero block left the head unchanged ({moved_diff})");
}

/// compact with its heads grown one stage finer (2 and 4 cm), generating 2 cm children of
/// only the best `keep` 4 cm voxels.
fn two_cm_heads(keep: usize) -> ModelConfig {
    ModelConfig { decoder_from: 0, generate_keep: keep, ..ModelConfig::compact() }
}

#[test]
fn a_finer_head_level_grown_from_a_trained_file_keeps_the_trained_levels() {
    let mut base = CpuModel::new(&ModelConfig::compact(), 1).unwrap().to_weights(Default::default()).unwrap();
    base.tensors.get_mut("head.scale").unwrap().data = vec![0.7, 1.3];
    let config = two_cm_heads(100_000);
    assert_eq!(config.head_strides(), vec![2, 4]);
    let fresh = CpuModel::new(&config, 2).unwrap().to_weights(Default::default()).unwrap();
    let (grown, copied, new) = ff3d::model::weights::init_from(fresh, &base);
    // New: the 2 cm level's output block and the 4 cm level's upsampling (the trained file's
    // 4 cm level was its finest and had none). Reused: everything else but the 8 cm head's
    // output block, which the grown graph no longer has.
    assert!(new.iter().all(|n| n.starts_with("decoder.0.") || n.starts_with("decoder.1.up")), "{new:?}");
    assert!(new.iter().any(|n| n.starts_with("decoder.0.out")) && new.iter().any(|n| n.starts_with("decoder.1.up_conv")), "{new:?}");
    let unused = base.tensors.keys().filter(|n| n.starts_with("decoder.1.out")).count();
    assert_eq!(copied, base.tensors.len() - unused);
    assert_eq!(grown.tensors["decoder.1.out.conv.weight"], base.tensors["decoder.0.out.conv.weight"]);
    assert_eq!(grown.tensors["decoder.3.up.conv.weight"], base.tensors["decoder.2.up.conv.weight"]);
    assert_eq!(grown.tensors["head.scale"].data, vec![0.7, 0.7], "each level takes the trained scale at its stride, the new one the finest's");
    // The grown model's 4 cm head is the trained model's 4 cm head (nothing pruned here).
    let scan = sim_scan(5);
    let voxels = ff3d::sparse::voxelize(&scan.xyz, &scan.rgb, 0.01);
    let a = &CpuModel::from_weights(&base).unwrap().forward(&voxels, false).unwrap()[0];
    let b = &CpuModel::from_weights(&grown).unwrap().forward(&voxels, false).unwrap()[1];
    assert_eq!((a.stride, b.stride), (4, 4));
    assert_eq!(a.coords, b.coords);
    let (ra, rb) = (a.reg.flatten_all().unwrap().to_vec1::<f32>().unwrap(), b.reg.flatten_all().unwrap().to_vec1::<f32>().unwrap());
    let diff = ra.iter().zip(&rb).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
    assert!(diff <= 1e-6, "the 4 cm head moved by {diff}");
}

#[test]
fn generation_pruning_makes_children_of_the_best_scored_voxels_only() {
    // Brute force: the 2 cm level holds the encoder's 2 cm voxels and the eight children of
    // each of the `keep` 4 cm voxels with the highest class logit (lower row first on ties).
    let scan = sim_scan(6);
    let voxels = ff3d::sparse::voxelize(&scan.xyz, &scan.rgb, 0.01);
    for keep in [1, 40, 300] {
        let model = CpuModel::new(&two_cm_heads(keep), 3).unwrap();
        let heads = model.forward(&voxels, false).unwrap();
        let (fine, coarse) = (&heads[0], &heads[1]);
        let logits: Vec<f32> = coarse.cls.flatten_all().unwrap().to_vec1().unwrap();
        let mut order: Vec<usize> = (0..coarse.coords.len()).collect();
        order.sort_by(|a, b| logits[*b].total_cmp(&logits[*a]).then(a.cmp(b)));
        let mut expected: std::collections::BTreeSet<[i32; 3]> = voxels.coords.iter().map(|c| c.map(|v| v.div_euclid(2) * 2)).collect();
        for &i in order.iter().take(keep) {
            let p = coarse.coords[i];
            for d in 0..8 {
                expected.insert([p[0] + (d & 1) * 2, p[1] + (d >> 1 & 1) * 2, p[2] + (d >> 2 & 1) * 2]);
            }
        }
        let got: std::collections::BTreeSet<[i32; 3]> = fine.coords.iter().copied().collect();
        assert_eq!(got.len(), fine.coords.len());
        assert_eq!(got, expected, "generate_keep {keep}");
        assert!(coarse.coords.len() > 300, "the test scan must have more 4 cm voxels than kept");
    }
}
