//! CLI handlers of the multi-view and pipeline commands: `replay`, `nbv`, `trial`, `bench nbv`.

use std::io::Read;
use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use ff3d::nbv::gaussian::Gaussian;
use ff3d::nbv::occlusion::{FruitTarget, OcclusionField};
use ff3d::nbv::planner::{plan, PlannerFruit, Robot};
use ff3d::params::Params;
use ff3d::trial::{run_trial, Coverage, Detector, Planner, TrialResult};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};

pub fn nbv_cmd(input: &Path, params: &Params) -> Result<()> {
    let mut text = String::new();
    if input == Path::new("-") {
        std::io::stdin().read_to_string(&mut text).context("reading the scene from stdin")?;
    } else {
        text = std::fs::read_to_string(input).with_context(|| format!("{}", input.display()))?;
    }
    let out = ff3d::nbv::scene_json::run(&text, params).map_err(anyhow::Error::msg)?;
    println!("{out}");
    Ok(())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// What `ff3d trial` runs (its command-line options).
pub struct TrialRun<'a> {
    pub trials: usize,
    pub apples: usize,
    pub views: usize,
    pub scans_per_view: usize,
    pub seed: u64,
    pub oracle: bool,
    pub planners: &'a str,
    /// Random reachable views sampled per scene for its coverage (0: none).
    pub coverage_views: usize,
}

pub fn trial_cmd(run: &TrialRun<'_>, scene: Option<&Path>, png: Option<&Path>, params: &Params, json: bool) -> Result<()> {
    let TrialRun { trials, apples, views, scans_per_view, seed, oracle, planners, coverage_views } = *run;
    if trials == 0 || views == 0 || scans_per_view == 0 {
        bail!("--trials, --views and --scans-per-view must be at least 1");
    }
    let planners: Vec<Planner> = planners
        .split(',')
        .map(|p| match p.trim() {
            "nbv" => Ok(Planner::Nbv),
            "random" => Ok(Planner::Random),
            "sweep" => Ok(Planner::Sweep),
            "true_view" => Ok(Planner::TrueView),
            other => bail!("--planners: unknown planner '{other}' (nbv, random, sweep, true_view)"),
        })
        .collect::<Result<_>>()?;
    let nbv = params.nbv.to_nbv()?;
    let mut config = ff3d::sim::scenario::load_config(scene).map_err(anyhow::Error::msg)?;
    config.scene.apples = apples;
    config.validate().map_err(anyhow::Error::msg)?;
    let weights = Path::new(&params.detect.weights);
    let model = if oracle {
        None
    } else {
        let w = ff3d::model::weights::Weights::load(weights).with_context(|| format!("detect.weights {} (use --oracle-detections to run without a model)", weights.display()))?;
        if let Some(warning) = params.colorize.check_weights(&w.provenance) {
            eprintln!("warning: {}: {warning}", weights.display());
        }
        Some(ff3d::infer::cpu::CpuModel::from_weights(&w)?)
    };
    let detector = match &model {
        Some(m) => Detector::Model(m, params.detect.to_detect()),
        None => Detector::Oracle,
    };
    let bar = crate::count_bar((trials * (planners.len() + usize::from(coverage_views > 0))) as u64, "trials");
    // A long run with --json or its stderr in a log file has no bar to draw: it says one line
    // per trial on stderr instead, so a log shows how far it got and what each trial scored.
    let line_per_trial = json || !std::io::IsTerminal::is_terminal(&std::io::stderr());
    if line_per_trial {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let started = Instant::now();
    let mut results: Vec<TrialResult> = Vec::new();
    let mut coverage: Vec<Coverage> = Vec::new();
    for t in 0..trials {
        for p in &planners {
            let r = run_trial(t + 1, seed + t as u64, &config, *p, views, scans_per_view, &detector, params).map_err(|e| anyhow::anyhow!("trial {} ({}): {e}", t + 1, p.name()))?;
            if line_per_trial {
                let s = &r.score;
                eprintln!(
                    "trial {}/{trials} (seed {}) {}: centre {:.2} mm, diameter {:.2} mm, found {}/{}, {} false positives ({:.0} s in all)",
                    t + 1,
                    r.seed,
                    p.name(),
                    s.centre_error_mm,
                    s.diameter_error_mm,
                    s.found,
                    s.apples,
                    s.false_positives,
                    started.elapsed().as_secs_f64()
                );
            }
            results.push(r);
            bar.inc(1);
        }
        if coverage_views > 0 {
            coverage.push(ff3d::trial::coverage(t + 1, seed + t as u64, &config, &nbv, coverage_views, views).map_err(|e| anyhow::anyhow!("trial {} (coverage): {e}", t + 1))?);
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let coverage_mean = |f: &dyn Fn(&Coverage) -> usize| (!coverage.is_empty()).then(|| coverage.iter().map(|c| f(c) as f64 / c.apples.max(1) as f64).sum::<f64>() / coverage.len() as f64);
    let (seeable_fraction, seeable_in_views_fraction) = (coverage_mean(&|c| c.seeable), coverage_mean(&|c| c.seeable_in_views));
    let mean_of = |p: Planner, f: &dyn Fn(&TrialResult) -> f64| {
        let v: Vec<f64> = results.iter().filter(|r| r.planner == p).map(f).filter(|x| x.is_finite()).collect();
        if v.is_empty() { f64::NAN } else { v.iter().sum::<f64>() / v.len() as f64 }
    };
    // Pooled over every found apple of a planner's trials: (sphere-fitted share, their mean
    // centre and diameter errors, the others' mean centre and diameter errors).
    let fitted_split = |p: Planner| {
        let rs: Vec<&TrialResult> = results.iter().filter(|r| r.planner == p).collect();
        let (found, fitted) = (rs.iter().map(|r| r.score.found).sum::<usize>(), rs.iter().map(|r| r.score.sphere_fitted).sum::<usize>());
        let sum = |f: &dyn Fn(&TrialResult) -> f64| rs.iter().map(|r| f(r)).filter(|x| x.is_finite()).sum::<f64>();
        let (fc, fd) = (sum(&|r| r.score.sphere_fitted as f64 * r.score.sphere_fitted_centre_error_mm), sum(&|r| r.score.sphere_fitted as f64 * r.score.sphere_fitted_diameter_error_mm));
        let (ac, ad) = (sum(&|r| r.score.found as f64 * r.score.centre_error_mm), sum(&|r| r.score.found as f64 * r.score.diameter_error_mm));
        let div = |a: f64, n: usize| if n == 0 { f64::NAN } else { a / n as f64 };
        (div(fitted as f64, found), div(fc, fitted), div(fd, fitted), div(ac - fc, found - fitted), div(ad - fd, found - fitted))
    };
    // Of the fruits the NBV plans were made for, the share outside the image at the chosen pose.
    let outside_share = |p: Planner| {
        let rs = results.iter().filter(|r| r.planner == p);
        let (out, all) = rs.fold((0, 0), |(o, a), r| (o + r.planned_targets_outside_frame, a + r.planned_targets));
        if all == 0 { f64::NAN } else { out as f64 / all as f64 }
    };
    let png = png.map(Path::to_path_buf).unwrap_or_else(|| Path::new("out/trial.png").to_path_buf());
    if let Some(dir) = png.parent() {
        std::fs::create_dir_all(dir).ok();
    }
    let series: Vec<(String, Vec<(f64, f64)>)> = planners.iter().map(|p| (format!("{} centre error (mm)", p.name()), results.iter().filter(|r| r.planner == *p).map(|r| (r.trial as f64, r.score.centre_error_mm)).collect())).collect();
    let series_ref: Vec<(&str, Vec<(f64, f64)>)> = series.iter().map(|(n, v)| (n.as_str(), v.clone())).collect();
    let chart = ff3d::plot::line_chart(&png, "mean fruit centre error after the last view", "trial", "mm", &series_ref);
    let detector_name = if oracle { "oracle (truth + noise)".to_string() } else { weights.display().to_string() };
    if json {
        let summary: serde_json::Map<String, serde_json::Value> = planners
            .iter()
            .map(|p| {
                let (share, fc, fd, oc, od) = fitted_split(*p);
                let fitted = serde_json::json!({ "share_of_found": share, "centre_error_mm": fc, "diameter_error_mm": fd, "others_centre_error_mm": oc, "others_diameter_error_mm": od });
                (p.name().to_string(), serde_json::json!({
                    // The errors are means over the trials that found an apple; these did not.
                    "trials_without_found_apples": results.iter().filter(|r| r.planner == *p && r.score.found == 0).count(),
                    "centre_error_mm": mean_of(*p, &|r| r.score.centre_error_mm),
                    "diameter_error_mm": mean_of(*p, &|r| r.score.diameter_error_mm),
                    "found_fraction": mean_of(*p, &|r| r.score.found_fraction),
                    "seen_fraction": mean_of(*p, &|r| r.seen as f64 / r.score.apples.max(1) as f64),
                    "detected_fraction": mean_of(*p, &|r| r.detected as f64 / r.score.apples.max(1) as f64),
                    "unconfirmed_fraction": mean_of(*p, &|r| r.unconfirmed as f64 / r.score.apples.max(1) as f64),
                    "false_positives": mean_of(*p, &|r| r.score.false_positives as f64),
                    "false_positives_near_apples": mean_of(*p, &|r| r.score.false_positives_near_apples as f64),
                    "plan_ms": mean_of(*p, &|r| r.plan_ms),
                    "planned_targets_outside_frame": outside_share(*p),
                    "sphere_fitted": fitted,
                }))
            })
            .collect();
        let coverage = (coverage_views > 0).then(|| serde_json::json!({ "views": coverage_views, "seeable_fraction": seeable_fraction, "seeable_in_views_fraction": seeable_in_views_fraction, "scenes": coverage }));
        // What made the run: the command line and every parameter not at its default (from
        // `-p` or a params file), so a JSON kept in docs/ says how it was run.
        let defaults: std::collections::HashMap<String, ff3d::params::ParamValue> = Params::default().entries().into_iter().map(|e| (e.name, e.value)).collect();
        let changed: serde_json::Map<String, serde_json::Value> =
            params.entries().into_iter().filter(|e| defaults.get(&e.name) != Some(&e.value)).map(|e| (e.name, serde_json::to_value(&e.value).unwrap_or_default())).collect();
        let command = std::env::args().collect::<Vec<_>>().join(" ");
        println!("{}", serde_json::json!({ "command": command, "params_changed": changed, "detector": detector_name, "trials": trials, "apples": apples, "views": views, "scans_per_view": scans_per_view, "seed": seed, "image_transport": params.topics.image_transport, "mean": summary, "results": results, "coverage": coverage, "png": chart.is_ok().then(|| png.display().to_string()) }));
        return Ok(());
    }
    let transport = if params.topics.image_transport == "compressed" { ", camera images through JPEG at quality 95 (topics.image_transport: compressed)" } else { "" };
    println!("{trials} trials, {apples} apples, {views} views of {scans_per_view} scan(s), detector {detector_name}, seeds {seed}–{}{transport}", seed + trials as u64 - 1);
    let mut header = format!("{:>5}", "trial");
    for p in &planners {
        header += &format!(" | {:>8} {:>8} {:>6}", format!("{} pos", p.name()), "diam", "found");
    }
    println!("{header}\n{}", "-".repeat(header.len()));
    for t in 1..=trials {
        let mut line = format!("{t:>5}");
        for p in &planners {
            let r = results.iter().find(|r| r.trial == t && r.planner == *p).expect("every trial ran every planner");
            line += &format!(" | {:>8.1} {:>8.1} {:>5.0}%", r.score.centre_error_mm, r.score.diameter_error_mm, 100.0 * r.score.found_fraction);
        }
        println!("{line}");
    }
    let mut line = format!("{:>5}", "mean");
    for p in &planners {
        line += &format!(" | {:>8.1} {:>8.1} {:>5.0}%", mean_of(*p, &|r| r.score.centre_error_mm), mean_of(*p, &|r| r.score.diameter_error_mm), 100.0 * mean_of(*p, &|r| r.score.found_fraction));
    }
    println!("{line}");
    println!("(pos, diam: mean centre and diameter error of the found apples, mm; found: apples matched one to one at IoU 0.25 of the diameter cubes)");
    for p in &planners {
        let none = results.iter().filter(|r| r.planner == *p && r.score.found == 0).count();
        if none > 0 {
            println!("{}: {none} trial(s) found no apple and are left out of the mean errors", p.name());
        }
    }
    println!(
        "seen (apples with >= {} Lidar points in some view, the most a detector could find) / detected (by some view's detections) / found (in the map) / unconfirmed (only a candidate below map.min_observations matches): {}",
        ff3d::train::trainer::MIN_EVAL_POINTS,
        planners
            .iter()
            .map(|p| {
                let frac = |f: &dyn Fn(&TrialResult) -> usize| 100.0 * mean_of(*p, &|r| f(r) as f64 / r.score.apples.max(1) as f64);
                format!("{} {:.0} / {:.0} / {:.0} / {:.0}%", p.name(), frac(&|r| r.seen), frac(&|r| r.detected), frac(&|r| r.score.found), frac(&|r| r.unconfirmed))
            })
            .collect::<Vec<_>>()
            .join(", ")
    );
    if let (Some(f), Some(g)) = (seeable_fraction, seeable_in_views_fraction) {
        let reached = coverage.iter().map(|c| c.views_reached).sum::<usize>() as f64 / coverage.len() as f64;
        println!(
            "seeable (>= {} Lidar points in one scan from some of {coverage_views} random reachable views, {reached:.0} reached on average; the ceiling of seen): {:.0}%; by the initial view and the best {} of them: {:.0}%",
            ff3d::train::trainer::MIN_EVAL_POINTS,
            100.0 * f,
            views - 1,
            100.0 * g
        );
    }
    if params.refine.enabled {
        let parts: Vec<String> = planners
            .iter()
            .map(|p| {
                let (share, fc, fd, oc, od) = fitted_split(*p);
                format!("{} {:.0}% ({fc:.1} / {fd:.1} mm; the rest {oc:.1} / {od:.1} mm)", p.name(), 100.0 * share)
            })
            .collect();
        println!("sphere-fitted share of the found apples (their centre / diameter error, pooled): {}", parts.join(", "));
    }
    if planners.contains(&Planner::Nbv) {
        println!("NBV planning: {:.1} ms per view (mean); {:.0}% of the fruits planned for lay outside the image at the chosen pose", mean_of(Planner::Nbv, &|r| r.plan_ms), 100.0 * outside_share(Planner::Nbv));
    }
    println!(
        "false positives per trial (of them within a diameter of an apple): {}",
        planners.iter().map(|p| format!("{} {:.1} ({:.1})", p.name(), mean_of(*p, &|r| r.score.false_positives as f64), mean_of(*p, &|r| r.score.false_positives_near_apples as f64))).collect::<Vec<_>>().join(", ")
    );
    match chart {
        Ok(()) => println!("chart {}", png.display()),
        Err(e) => eprintln!("warning: no chart: {e}"),
    }
    Ok(())
}

/// A canopy-like random scene: `n` flat Gaussians in a 0.4 × 0.8 × 0.6 m box in front of the
/// robot, `m` fruits inside it.
fn bench_scene(n: usize, m: usize) -> (Vec<Gaussian>, Vec<PlannerFruit>) {
    let mut rng = rand::rngs::StdRng::seed_from_u64(42);
    let gaussians = (0..n)
        .map(|_| {
            let mean = Vector3::new(rng.random_range(0.85..1.25), rng.random_range(-0.4..0.4), rng.random_range(0.0..0.6));
            let rot = UnitQuaternion::from_euler_angles(rng.random_range(-3.0..3.0), rng.random_range(-1.5..1.5), rng.random_range(-3.0..3.0));
            Gaussian::from_rotation_scales(mean, rot, Vector3::new(rng.random_range(0.005..0.02), rng.random_range(0.005..0.02), 0.004)).expect("positive scales")
        })
        .collect();
    let fruits = (0..m)
        .map(|i| PlannerFruit {
            id: i as u32,
            target: FruitTarget { center: Vector3::new(rng.random_range(0.9..1.15), rng.random_range(-0.3..0.3), rng.random_range(0.1..0.5)), radius: 0.035 },
            seen_occlusion_m: f64::INFINITY,
            sphere_fit: false,
            seen_from: Vec::new(),
        })
        .collect();
    (gaussians, fruits)
}

pub fn bench_nbv(n: usize, m: usize, iterations: u32, params: &Params, json: bool) -> Result<()> {
    if m == 0 || iterations == 0 {
        bail!("--fruits and --iterations must be at least 1");
    }
    let nbv = params.nbv.to_nbv()?;
    let (gaussians, fruits) = bench_scene(n, m);
    let t = Instant::now();
    let field = OcclusionField::new(gaussians, nbv.cull_sigma);
    let build_ms = t.elapsed().as_secs_f64() * 1e3;
    let cfg = ff3d::sim::scenario::SimConfig::default();
    let session = ff3d::sim::scenario::Session::new(&cfg, 0).map_err(anyhow::Error::msg)?;
    let joints = session.reach(&session.scan_path(1)[0], &ff3d::nbv::ur5::HOME).context("bench view unreachable")?;
    let camera = session.camera_at(&joints);
    let p = camera.translation.vector;
    let targets: Vec<FruitTarget> = fruits.iter().map(|f| f.target).collect();
    let time = |f: &dyn Fn() -> f64, reps: u32| {
        let mut v = Vec::new();
        let mut sink = 0.0;
        for _ in 0..reps {
            let t = Instant::now();
            sink += f();
            v.push(t.elapsed().as_secs_f64() * 1e3);
        }
        (median(v), sink)
    };
    let (culled_ms, a) = time(&|| targets.iter().map(|t| field.raw_occlusion(&p, t)).sum(), iterations);
    let (all_ms, b) = time(&|| targets.iter().map(|t| field.raw_occlusion_all(&p, t)).sum(), iterations.div_ceil(4).max(3));
    let (grad_ms, _) = time(&|| targets.iter().map(|t| field.raw_occlusion_grad(&p, t).0).sum(), iterations);
    let robot = Robot { t_tool0_camera: session.t_tool0_camera, limits: ff3d::nbv::ur5::JointLimits::default(), fov: Some(ff3d::nbv::frame::FieldOfView::from_camera(&session.camera)) };
    let mut plans = Vec::new();
    let mut last = None;
    for _ in 0..iterations.div_ceil(10).max(5) {
        let t = Instant::now();
        let r = plan(&field, &fruits, &camera, &joints, &robot, &nbv);
        plans.push(t.elapsed().as_secs_f64() * 1e3);
        last = Some(r);
    }
    let r = last.expect("at least one plan");
    let plan_ms = median(plans);
    // Culling drops only Gaussians below exp(-k^2/2) on the ray: the sums agree closely.
    let per_rep = |sum: f64, reps: u32| sum / reps as f64;
    let culling_error = (per_rep(a, iterations) - per_rep(b, iterations.div_ceil(4).max(3))).abs() / per_rep(b, iterations.div_ceil(4).max(3)).max(1e-300);
    if json {
        println!("{}", serde_json::json!({
            "gaussians": n, "fruits": m, "bvh_build_ms": build_ms,
            "occlusion_ms": culled_ms, "occlusion_brute_force_ms": all_ms, "speedup": all_ms / culled_ms,
            "occlusion_with_gradient_ms": grad_ms,
            "nbv_ms": plan_ms, "nbv_iterations": r.iterations, "nbv_starts": r.starts, "nbv_status": r.status,
            "ig_before": r.ig_before, "ig_after": r.ig_after, "culling_relative_error": culling_error,
        }));
    } else {
        println!("{n} Gaussians x {m} fruits (single thread):");
        println!("  occlusion levels        {culled_ms:.3} ms (BVH culling at {} sigma)   brute force {all_ms:.3} ms   ratio x{:.1}   (relative difference {culling_error:.1e})", nbv.cull_sigma, all_ms / culled_ms);
        println!("  with gradient           {grad_ms:.3} ms");
        println!("  BVH build               {build_ms:.3} ms");
        println!("  whole NBV optimisation  {plan_ms:.2} ms (median; {} starts, {} iterations, {:?}; IG {:.6} -> {:.6})", r.starts, r.iterations, r.status, r.ig_before, r.ig_after);
    }
    Ok(())
}

pub fn replay_cmd(bag: &Path, out: Option<&Path>, copy_inputs: bool, params: &Params, json: bool) -> Result<()> {
    let out = out.map(Path::to_path_buf).unwrap_or_else(|| {
        let stem = bag.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "bag".into());
        Path::new("out").join(format!("{stem}_ff3d.mcap"))
    });
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_style(indicatif::ProgressStyle::with_template("{spinner} replaying {msg} ({elapsed})").expect("valid template"));
    if json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let r = ff3d::node::replay::replay(bag, &out, params, copy_inputs, |n| {
        bar.set_message(format!("{n} messages"));
        bar.tick();
    })?;
    bar.finish_and_clear();
    if json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        print_replay_report(&r, params);
    }
    // The report (and the output bag) hold everything before the damage; the exit status says
    // the input was not whole, as colorize and info say it.
    if let Some(e) = &r.read_error {
        bail!("input bag is damaged; everything before the damage was replayed into {}: {e}", r.out);
    }
    Ok(())
}

fn print_replay_report(r: &ff3d::node::replay::ReplayReport, params: &Params) {
    println!("replayed {} -> {}", r.bag, r.out);
    println!("  {}", r.executor);
    if let Some(w) = &r.colouring_warning {
        println!("  warning: {w}");
    }
    for w in r.image_transport_hint.iter().chain(&r.missing_inputs) {
        println!("  warning: {w}");
    }
    println!("  messages        {} in, {} out", r.messages_in, r.messages_out);
    if r.recorded_outputs > 0 {
        println!("  recorded        {} messages on this node's output topics in the input (an earlier run's) copied under {}/…", r.recorded_outputs, ff3d::node::replay::RECORDED_PREFIX);
    }
    if params.detect.accumulate_scans > 1 {
        println!(
            "  scans           {} processed, detected in {} windows of up to {} scans from one pose ({} detections: {:?} per window; scans in the last window, detected at the bag's end: {})",
            r.scans, r.detector_runs, params.detect.accumulate_scans, r.detections, r.detections_per_scan, r.scans_in_last_window
        );
    } else {
        println!("  scans           {} processed ({} detections: {:?} per scan)", r.scans, r.detections, r.detections_per_scan);
    }
    println!(
        "  fruit map       {} fruits ({} candidates below map.min_observations; {} merged into another entry of the same fruit), {} obstacle Gaussians, {} NBV plans ({} reachable)",
        r.fruits, r.candidate_fruits, r.merged_fruits, r.obstacle_gaussians, r.nbv_plans, r.nbv_reachable
    );
    if r.tf_from_camera_pose > 0 {
        println!("  tf              {} /tf transforms {} -> the camera frame written from {} (the input has no /tf), for viewers", r.tf_from_camera_pose, params.frames.base, params.resolve_topic(&params.topics.camera_pose));
    }
    if params.obstacles.max_range_m > 0.0 {
        println!("  obstacle range  {} Lidar returns beyond obstacles.max_range_m {} m grew no obstacle", r.beyond_obstacle_range, params.obstacles.max_range_m);
    }
    if params.map.crop_box_m.len() == 6 {
        println!("  crop box        {} detections outside map.crop_box_m {:?}, not mapped", r.outside_crop_box, params.map.crop_box_m);
    }
    if r.non_finite_points > 0 || r.points_outside_detector_grid > 0 {
        println!(
            "  points left out {} with a NaN or infinite coordinate, {} beyond the detector grid's reach (kilometres away: a corrupt cloud)",
            r.non_finite_points, r.points_outside_detector_grid
        );
    }
    if r.points_beyond_detector_range > 0 {
        println!("  detector range  {} points farther than detect.max_range_m {} m from the camera, not detected", r.points_beyond_detector_range, params.detect.max_range_m);
    }
    if r.non_finite_detections > 0 {
        println!("  rejected        {} x detection with a non-finite centre, size or score (not mapped)", r.non_finite_detections);
    }
    if params.refine.enabled {
        let (d, m) = (r.refine_detections, r.refine_map);
        println!("  sphere refine   detections: {} fitted, {} kept as detected; map fruits: {} fitted, {} kept (summed over scans)", d.refined, d.kept, m.refined, m.kept);
    }
    let t = r.median_ms;
    println!("  latency (median ms)  decode {:.1}  colorize {:.1}  detect {:.1}  fill {:.1}  refine {:.1}  map {:.2}  obstacles {:.1}  nbv {:.1}  total {:.1}", t.decode, t.colorize, t.detect, t.fill, t.refine, t.map, t.obstacles, t.nbv, t.total);
    let s = r.inputs.sync;
    println!(
        "  sync            {} matched ({} of them without a pose); dropped: {} without image, {} without pose, {} queue full, {} late; {} time resets",
        s.matched, s.matched_without_pose, s.no_image, s.no_pose, s.queue_full, s.late, r.inputs.time_resets
    );
    if r.inputs.extrinsic_from_params > 0 && params.extrinsic.source == "tf_static" {
        println!("  note            {} cloud(s) coloured with the extrinsic.* parameters: no camera-Lidar transform on {}: {}", r.inputs.extrinsic_from_params, params.resolve_topic(&params.topics.tf_static), r.inputs.extrinsic_from_params_reason.as_deref().unwrap_or(""));
    }
    if let Some(frames) = r.inputs.camera_frame_mismatch_frames.as_deref() {
        println!("  note            {} scan(s) with the image in another frame than CameraInfo ({frames}): the image's used", r.inputs.camera_frame_mismatch);
    }
    for (reason, n) in r.inputs.rejected.iter().chain(r.failed_scans.iter()) {
        println!("  rejected        {n} x {reason}");
    }
    if let Some(e) = &r.read_error {
        println!("  read stopped    {e}");
    }
    if let Some(a) = r.accuracy {
        println!("  accuracy vs /ff3d/ground_truth: {}/{} apples found ({:.0}%), centre error {:.1} mm, diameter error {:.1} mm, {} false positives", a.found, a.apples, 100.0 * a.found_fraction, a.centre_error_mm, a.diameter_error_mm, a.false_positives);
    }
}

/// The pipeline per scan as the node runs it, without the DDS transport: decode, sync,
/// colorize, detect, map, obstacles, NBV, output messages and their CDR encoding. The
/// baseline is the node's detector alone on the same points, measured in the same run.
pub fn bench_node(bag: &Path, passes: u32, params: &Params, json: bool) -> Result<()> {
    use ff3d::node::core::{InputCounters, InputStage, Perception};
    if passes == 0 {
        bail!("--passes must be at least 1");
    }
    let reader = ff3d::bag::BagReader::open(bag)?;
    // Read once, outside the timing; decoded in each pass as the node decodes its messages.
    let mut messages = Vec::new();
    // A damaged bag is timed as far as it reads (as replay processes it).
    let mut read_error = None;
    for m in reader.messages(&[])? {
        match m {
            Ok(m) => messages.push(m),
            Err(e) => {
                read_error = Some(e.to_string());
                break;
            }
        }
    }
    let t = params.input_topics();
    // What was not timed in one pass, reason → count: messages the input stage refused (one
    // that does not decode included; its counters, the synchronizer's too) and scans the
    // pipeline could not process or detect.
    let (mut inputs_first_pass, mut failed_scans) = (InputCounters::default(), std::collections::BTreeMap::<String, u64>::new());
    let mut totals: Vec<f64> = Vec::new();
    let mut stages: Vec<ff3d::node::core::StageTimes> = Vec::new();
    let mut encode_ms: Vec<f64> = Vec::new();
    let mut detect_only: Vec<f64> = Vec::new();
    // The baseline's own colouring, with the node's parameters.
    let (mut colorizer, colorize_params) = (ff3d::sensor::colorize::Colorizer::default(), params.colorize.to_colorize());
    let bar = indicatif::ProgressBar::new(passes as u64 * messages.len() as u64);
    bar.set_style(indicatif::ProgressStyle::with_template("timing [{bar:30}] {pos}/{len} messages ({elapsed})").expect("valid template").progress_chars("=> "));
    if json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    // Which executor was timed (`detect.executor: auto` picks one), as replay reports it.
    let mut executor = String::new();
    for pass in 0..passes {
        // A fresh node per pass: the map and obstacles start empty, as on the robot.
        let mut perception = Perception::new(params)?;
        executor.clone_from(&perception.executor_line);
        let mut inputs = InputStage::new(params)?;
        let count = |counts: &mut std::collections::BTreeMap<String, u64>, reason: String| {
            if pass == 0 {
                ff3d::node::core::count_reason(counts, reason, 1);
            }
        };
        // One scan through the pipeline, then the baseline on it. Timed from `started`: the
        // decoding of the message that completed the scan (the cloud, or the image or pose that
        // came after it), or for a scan after the first that one message or the bag's end
        // released, from when the one before it was done.
        let mut time_scan = |scan: ff3d::node::core::ScanInput, started: Instant, perception: &mut Perception| -> Result<()> {
            let out = match ff3d::node::core::guarded("the scan", || Some(perception.process(&scan))).expect("a result") {
                Ok(out) => out,
                Err(e) => {
                    count(&mut failed_scans, e);
                    return Ok(());
                }
            };
            if let Some(e) = &out.detection_error {
                count(&mut failed_scans, e.clone());
                return Ok(());
            }
            let te = Instant::now();
            let msgs = ff3d::node::convert::output_messages(perception, &out);
            let mut bytes = msgs.detections.as_ref().map_or(0, |m| ff3d::msgs::encode(m).len()) + msgs.colored.as_ref().map_or(0, |m| ff3d::msgs::encode(m).len());
            for m in msgs.markers.iter().chain(&msgs.obstacle_markers) {
                bytes += ff3d::msgs::encode(m).len();
            }
            if let Some(m) = &msgs.fruits {
                bytes += ff3d::msgs::encode(m).len();
            }
            std::hint::black_box(bytes);
            encode_ms.push(te.elapsed().as_secs_f64() * 1e3);
            totals.push(started.elapsed().as_secs_f64() * 1e3);
            stages.push(out.times);
            // Baseline: the node's detector (its executor) alone on the scan's detector
            // input, through the same input stage (grid reach, thinning): the scan coloured
            // again here, so a `hidden_points_rgb` model gets its hidden returns too.
            let colored = scan.colour(&mut colorizer, &colorize_params).map_err(|e| anyhow::anyhow!("{}: {e}", e.topic(&t)))?.colored;
            let td = Instant::now();
            let input = ff3d::infer::detector_input(&colored, perception.detector.config(), params.detect.max_points as usize, params.detect.max_range_m);
            std::hint::black_box(perception.detector.detect(&input.xyz, &input.rgb, &params.detect.to_detect())?);
            detect_only.push(td.elapsed().as_secs_f64() * 1e3);
            Ok(())
        };
        for msg in &messages {
            bar.inc(1);
            let mut started = Some(Instant::now());
            for scan in inputs.push_bag_message(msg) {
                time_scan(scan, started.take().unwrap_or_else(Instant::now), &mut perception)?;
            }
        }
        // The scans the synchronizer still holds at the bag's end, as replay flushes them.
        for scan in inputs.flush() {
            time_scan(scan, Instant::now(), &mut perception)?;
        }
        if pass == 0 {
            inputs_first_pass = inputs.counters_now();
        }
    }
    bar.finish_and_clear();
    let (rejected, sync) = (&inputs_first_pass.rejected, inputs_first_pass.sync);
    let not_timed: Vec<String> = rejected.iter().chain(&failed_scans).map(|(reason, n)| format!("{n} x {reason}")).chain(read_error.iter().map(|e| format!("the bag is damaged: {e}"))).collect();
    if totals.is_empty() {
        let channels = ff3d::bag::BagReader::open(bag)?.channels();
        let hints: Vec<String> = ff3d::node::core::image_transport_hint(&channels, params).into_iter().chain(ff3d::node::core::missing_inputs(&channels, &t, params)).collect();
        let hint = if hints.is_empty() { String::new() } else { format!(" ({})", hints.join("; ")) };
        let skipped = if not_timed.is_empty() { String::new() } else { format!("; not timed: {}", not_timed.join("; ")) };
        bail!("{}: no synchronized scan to time{hint}{skipped}", bag.display());
    }
    let med = |v: &[f64]| median(v.to_vec());
    let stage = |f: &dyn Fn(&ff3d::node::core::StageTimes) -> f64| med(&stages.iter().map(f).collect::<Vec<_>>());
    let (total, base) = (med(&totals), med(&detect_only));
    let breakdown = serde_json::json!({
        "decode_ms": stage(&|s| s.decode), "colorize_ms": stage(&|s| s.colorize), "detect_ms": stage(&|s| s.detect), "fill_ms": stage(&|s| s.fill), "refine_ms": stage(&|s| s.refine),
        "map_ms": stage(&|s| s.map), "obstacles_ms": stage(&|s| s.obstacles), "nbv_ms": stage(&|s| s.nbv), "messages_ms": med(&encode_ms),
    });
    if json {
        println!("{}", serde_json::json!({ "bag": bag.display().to_string(), "scans": totals.len(), "total_ms": total, "detector_only_ms": base, "ratio_total_to_detector": total / base, "passes": passes, "executor": executor, "stages": breakdown, "rejected_inputs": rejected, "failed_scans": failed_scans, "sync": sync, "read_error": read_error }));
    } else {
        println!("{} scans of {} ({passes} passes), median per scan; {executor}:", totals.len(), bag.display());
        println!("  cloud in -> outputs encoded  {total:.1} ms   (detector alone {base:.1} ms; ratio x{:.2})", total / base);
        for (k, v) in breakdown.as_object().expect("object") {
            println!("    {k:<14} {:.2}", v.as_f64().unwrap_or(f64::NAN));
        }
        println!("  (DDS transport not included: see README)");
        for line in &not_timed {
            println!("  not timed (a pass): {line}");
        }
        if sync.no_image + sync.no_pose + sync.queue_full + sync.late > 0 {
            println!("  clouds the synchronizer dropped (a pass): no image {}, no pose {}, queue full {}, late {}", sync.no_image, sync.no_pose, sync.queue_full, sync.late);
        }
    }
    // Figures printed, but of part of the bag: the exit status says so (as replay's does).
    if let Some(e) = read_error {
        bail!("{}: the bag is damaged; the figures above time only the scans before the damage: {e}", bag.display());
    }
    Ok(())
}
