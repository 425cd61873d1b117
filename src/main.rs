//! The `ff3d` command line.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};

use ff3d::bag::{BagReader, BagWriter, QosKind};
use ff3d::geometry::{iso_to_pose, iso_to_transform};
use ff3d::msgs::{self, Header, PoseStamped, TFMessage, Time, TransformStamped};
use ff3d::params::Params;
use ff3d::sensor::colorize::ColorizeParams;
use ff3d::sensor::pointcloud::build_cloud;
use ff3d::sim::board::BoardScene;

#[derive(Parser)]
#[command(name = "ff3d", version, about = "FF3D fruit detection and next-best-view planning (ROS 2)")]
struct Cli {
    #[command(flatten)]
    global: GlobalArgs,
    #[command(subcommand)]
    command: Command,
}

#[derive(Args)]
struct GlobalArgs {
    /// ROS 2 params file (default: launch_params/ff3d.yaml when it exists; play and echo take none).
    #[arg(long, global = true)]
    params_file: Option<PathBuf>,
    /// Override one parameter, `key:=value` (repeatable; play and echo take none).
    #[arg(long = "param", short = 'p', global = true, value_name = "KEY:=VALUE")]
    params: Vec<String>,
}

#[derive(Subcommand)]
enum Command {
    /// Topics, types, message counts, time range and rates of a bag.
    Info {
        bag: PathBuf,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
        /// Write every message, decoded, as JSON lines to this file (`-` for stdout); byte
        /// arrays named `data` are given as their length and CRC-32.
        #[arg(long, value_name = "FILE")]
        dump: Option<PathBuf>,
    },
    /// Copy a bag and add the coloured cloud of every synchronized scan.
    Colorize {
        bag: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Write the analytic two-plane colorization scene as a bag.
    Synth {
        #[arg(long)]
        out: PathBuf,
        /// Number of scans (the board moves 2 cm between them).
        #[arg(long, default_value_t = 3)]
        scans: u32,
        #[arg(long, default_value_t = 640)]
        width: u32,
        #[arg(long, default_value_t = 360)]
        height: u32,
    },
    /// Simulate an orchard scan session on the UR5 and write it as a bag with ground truth.
    Sim {
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Views along the scan path.
        #[arg(long, default_value_t = 3)]
        views: usize,
        #[arg(long)]
        out: PathBuf,
        /// Simulation config (JSON; any subset of `ff3d sim-config` output).
        #[arg(long)]
        scene: Option<PathBuf>,
        /// Also write the camera image and a view of the coloured cloud per view.
        #[arg(long, value_name = "DIR")]
        png: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Write a training set: coloured points and box labels per simulated scan.
    Dataset {
        /// Seed range, `A..B` (B excluded).
        #[arg(long)]
        seeds: String,
        #[arg(long, default_value_t = 3)]
        views: usize,
        /// Also this many views per seed looking at a random apple from the poses the trials'
        /// next views take (1–1.3 m, from the sides and below too), after the arc's views.
        #[arg(long, default_value_t = 0)]
        apple_views: usize,
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        scene: Option<PathBuf>,
    },
    /// Score colorization against the simulator's truth: which surface each pixel shows.
    ColorizeEval {
        #[arg(long, default_value_t = 8)]
        seed: u64,
        #[arg(long, default_value_t = 2)]
        views: usize,
        #[arg(long)]
        scene: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Train the detector on a dataset (see README: training sets).
    Train {
        /// Architecture: compact or paper.
        #[arg(long, default_value = "compact")]
        config: String,
        #[arg(long)]
        data: PathBuf,
        /// Validation set (per-epoch AP); default: none.
        #[arg(long)]
        val: Option<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 12)]
        epochs: usize,
        #[arg(long, default_value_t = 0.001)]
        lr: f64,
        #[arg(long, default_value_t = 2)]
        batch: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Train without the occlusion loss (plain FCAF3D losses).
        #[arg(long)]
        no_occlusion: bool,
        /// Continue from the checkpoint at --out (its epoch count is kept).
        #[arg(long)]
        resume: bool,
        /// Residual blocks on each head level (the config's `decoder_blocks`; compact and
        /// paper have 0).
        #[arg(long)]
        decoder_blocks: Option<usize>,
        /// The encoder stage the decoder starts at (the config's `decoder_from`: the finest
        /// head's stride is that stage's). With --init-from, a finer one than the file's grows
        /// a new finest head level.
        #[arg(long)]
        decoder_from: Option<usize>,
        /// The config's `generate_keep`: a head level generates children of only this many
        /// of its voxels, the best scored (0: all of them).
        #[arg(long)]
        generate_keep: Option<usize>,
        /// Assign each fruit on every head level (its best locations on each), not on one
        /// level by FCAF3D's rule: the coarser head, whose scores prune the finer level, keeps
        /// learning the fruit.
        #[arg(long)]
        assign_every_level: bool,
        /// Also feed the model the points inside the image that the camera could not see
        /// (hidden by parallax), in the config's `hidden_points_rgb` colour (pure blue): it
        /// can then find fruit from their shape where a leaf hides them from the camera.
        #[arg(long)]
        hidden_points: bool,
        /// The classes the model detects, comma-separated, as the labels' `class` names them
        /// (default: the config's, `apple`). With --init-from a new list trains a new
        /// classification layer; the rest is copied.
        #[arg(long, value_delimiter = ',')]
        classes: Option<Vec<String>>,
        /// Start from this trained file (same config but for the decoder options above) instead of random
        /// weights: every tensor found there with the same shape is copied (new decoder blocks
        /// start as the identity); its commands and history are kept in the new file. Epochs
        /// count from 0.
        #[arg(long, conflicts_with = "resume")]
        init_from: Option<PathBuf>,
        /// What the centerness head learns: the paper's centerness, or the IoU of each
        /// positive location's predicted box with its fruit (a score that ranks box quality).
        #[arg(long, value_enum, default_value_t = ff3d::train::loss::QualityTarget::Centerness)]
        centerness_target: ff3d::train::loss::QualityTarget,
        #[arg(long)]
        json: bool,
    },
    /// Evaluate weights on a dataset: AP/AR at IoU 0.25 and 0.5, centre and diameter errors.
    Eval {
        #[arg(long)]
        weights: PathBuf,
        #[arg(long)]
        data: PathBuf,
        /// Write the precision-recall chart here (default: out/STEM.pr.png in the working
        /// directory, STEM the weight file's name; beside the weights it would overwrite the
        /// chart a model file ships with).
        #[arg(long)]
        png: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// What a weight file is and how it was made: config, training commands (resumes
    /// included), the per-epoch history; `--png` charts the history.
    Weights {
        weights: PathBuf,
        #[arg(long)]
        png: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// The ROS 2 node: subscribe, colorize, detect, map, plan, publish (until Ctrl-C).
    /// Takes the usual ROS 2 arguments: --ros-args -p name:=value -r __node:=n -r __ns:=/ns
    /// -r from:=to --params-file F.
    Node {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        ros_args: Vec<String>,
    },
    /// Publish a bag's topics over DDS with their recorded timing.
    Play {
        bag: PathBuf,
        /// Speed factor (2 = twice as fast).
        #[arg(long, default_value_t = 1.0)]
        rate: f64,
        /// Start over at the end.
        #[arg(long = "loop")]
        looped: bool,
        /// Only these topics (repeatable; default: all).
        #[arg(long = "topic")]
        topics: Vec<String>,
    },
    /// Print a DDS topic's messages as JSON lines (like `ros2 topic echo`).
    Echo {
        topic: String,
        /// Message type, e.g. vision_msgs/msg/Detection3DArray.
        #[arg(long = "type")]
        type_name: String,
        /// Stop after this many messages.
        #[arg(long, default_value_t = 1)]
        count: u64,
        /// Stop after this many seconds.
        #[arg(long, default_value_t = 30.0)]
        timeout: f64,
        /// Subscribe best effort instead of reliable.
        #[arg(long)]
        best_effort: bool,
        /// Subscribe transient local, keep last 1000 (as rqt_console subscribes /rosout): also
        /// get what the publisher keeps of its earlier messages (/rosout, /tf_static,
        /// ~/obstacle_markers); matches transient-local publishers only.
        #[arg(long, conflicts_with = "best_effort")]
        transient_local: bool,
    },
    /// Run the node's whole pipeline on a bag and write every output topic to an MCAP.
    Replay {
        bag: PathBuf,
        /// Output bag (default: out/<bag name>_ff3d.mcap).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Write only the outputs, not a copy of the input messages.
        #[arg(long)]
        outputs_only: bool,
        #[arg(long)]
        json: bool,
    },
    /// Plan a next-best view offline: scene JSON in (`-` for stdin), plan JSON out (README).
    Nbv {
        #[arg(long)]
        input: PathBuf,
    },
    /// Closed-loop multi-view trials in the simulator (the paper's Table 2 protocol).
    Trial {
        #[arg(long, default_value_t = 6)]
        trials: usize,
        #[arg(long, default_value_t = 9)]
        apples: usize,
        #[arg(long, default_value_t = 3)]
        views: usize,
        /// Lidar scans the arm holds each view for, each detected and mapped like the node does
        /// (the rosette's coverage grows with each scan).
        #[arg(long, default_value_t = 1)]
        scans_per_view: usize,
        /// Scene seed of the first trial (trial k uses scene seed + k − 1).
        #[arg(long, default_value_t = 5000)]
        seed: u64,
        /// Ground truth with detector-like noise and misses instead of the trained detector.
        #[arg(long)]
        oracle_detections: bool,
        /// Planners to compare (comma-separated): nbv, random, sweep, true_view (the best view by the scene's true geometry: an upper bound for any planner).
        #[arg(long, default_value = "nbv,random,sweep")]
        planners: String,
        /// Also sample this many random reachable views per scene (Lidar only) and count the
        /// apples some single scan of them sees with 10 or more returns (the ceiling of
        /// `seen` for any planner), and those the initial view plus the best `views - 1` of
        /// them see (0: off).
        #[arg(long, default_value_t = 0)]
        coverage_views: usize,
        /// Simulation config (JSON; any subset of `ff3d sim-config` output).
        #[arg(long)]
        scene: Option<PathBuf>,
        /// Chart of each planner's centre error, trial by trial (default: out/trial.png).
        #[arg(long)]
        png: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Print the default simulation config (JSON) to edit and pass with --scene.
    SimConfig,
    /// Benchmarks.
    #[command(subcommand)]
    Bench(Bench),
    /// List every parameter with its value and meaning.
    Params {
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum Bench {
    /// Detector latency on a 100 000-point simulated scan.
    Detect {
        #[arg(long, default_value = "cpu")]
        executor: String,
        /// Architecture when no --weights: compact or paper (random weights).
        #[arg(long, default_value = "compact")]
        config: String,
        #[arg(long)]
        weights: Option<PathBuf>,
        /// Timed scans per executor (the median is reported).
        #[arg(long, default_value_t = 5)]
        iterations: u32,
        #[arg(long)]
        json: bool,
    },
    /// End-to-end latency per scan of the node's pipeline (cloud in -> detections out) on a bag,
    /// with the per-stage breakdown.
    Node {
        #[arg(default_value = "bags/orchard_demo.mcap")]
        bag: PathBuf,
        /// Passes over the bag's scans.
        #[arg(long, default_value_t = 3)]
        passes: u32,
        #[arg(long)]
        json: bool,
    },
    /// Occlusion levels (1500 Gaussians x 30 fruits) and one whole NBV optimisation.
    Nbv {
        #[arg(long, default_value_t = 1500)]
        gaussians: usize,
        #[arg(long, default_value_t = 30)]
        fruits: usize,
        /// Timed repetitions of the occlusion levels (a tenth as many whole optimisations).
        #[arg(long, default_value_t = 200)]
        iterations: u32,
        #[arg(long)]
        json: bool,
    },
    /// One simulated scan (Lidar points + 1280x720 image), BVH against brute force.
    Sim {
        /// The simulated scene.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long)]
        json: bool,
    },
    /// Colorization of one scan, against a plain projection-only baseline.
    Colorize {
        #[arg(long, default_value_t = 100_000)]
        points: usize,
        #[arg(long, default_value_t = 1280)]
        width: u32,
        #[arg(long, default_value_t = 720)]
        height: u32,
        #[arg(long, default_value_t = 200)]
        iterations: u32,
        #[arg(long)]
        json: bool,
    },
}

fn load_params(global: &GlobalArgs) -> Result<Params> {
    let default = Path::new("launch_params/ff3d.yaml");
    let file = match &global.params_file {
        Some(p) => Some(p.as_path()),
        None if default.exists() => Some(default),
        None => {
            eprintln!("note: {} not found; using built-in parameter defaults", default.display());
            None
        }
    };
    Params::load(file, &global.params).context("loading parameters")
}

mod cli_pipeline;

/// A flag set by SIGINT or SIGTERM; a second one ends the process at once. Call it before
/// any thread starts: the two signals are blocked in this thread, and so in every thread
/// started after it, and taken by one thread of their own. A signal handled on a DDS
/// event-loop thread would interrupt its epoll_wait, and RustDDS ends the loop on that error,
/// so nothing published after it (the node's last window at shutdown) would be sent.
fn stop_on_signal() -> Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    use std::sync::atomic::{AtomicBool, Ordering};
    // SAFETY: plain libc calls on a local, initialised signal set.
    let set = unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGINT);
        libc::sigaddset(&mut set, libc::SIGTERM);
        let rc = libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut());
        if rc != 0 {
            bail!("blocking SIGINT and SIGTERM: {}", std::io::Error::from_raw_os_error(rc));
        }
        set
    };
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || loop {
            let mut sig = 0;
            // SAFETY: `set` is initialised and `sig` a valid out-pointer.
            if unsafe { libc::sigwait(&set, &mut sig) } != 0 {
                eprintln!("warning: waiting for signals failed; SIGINT/SIGTERM will not stop ff3d");
                break;
            }
            if flag.swap(true, Ordering::Relaxed) {
                // _exit: no atexit handlers or static destructors (Mesa's) under running threads.
                // SAFETY: ends the process; nothing after it runs.
                unsafe { libc::_exit(128 + sig) };
            }
        })
        .context("starting the signal thread")?;
    Ok(stop)
}

/// `ff3d node`: parameters from the params file(s) keyed by the node's name, then `-p`
/// overrides, then `-r __node:=` / `__ns:=`.
fn node_cmd(global: &GlobalArgs, ros_args: &[String]) -> Result<()> {
    let ros = ff3d::node::ros::parse_ros_args(ros_args)?;
    let name = ros.node_name.clone().unwrap_or_else(|| Params::default().node.name);
    let mut params = Params::default();
    let default = Path::new("launch_params/ff3d.yaml");
    let mut files: Vec<PathBuf> = global.params_file.iter().cloned().collect();
    if files.is_empty() && ros.params_files.is_empty() && default.exists() {
        files.push(default.to_path_buf());
    }
    files.extend(ros.params_files.iter().cloned());
    // With `-r __ns:=/left` a file's `/left/ff3d:` block is this node's and `/right/ff3d:` not.
    let qualified = match &ros.namespace {
        Some(ns) => format!("/{}/{name}", ns.trim_matches('/')).replace("//", "/"),
        None => name.clone(),
    };
    for f in &files {
        params.apply_file(f, &qualified).with_context(|| format!("params file {}", f.display()))?;
    }
    params.apply_overrides(&global.params)?;
    params.apply_overrides(&ros.overrides)?;
    if let Some(n) = ros.node_name.clone() {
        params.node.name = n;
    }
    if let Some(ns) = ros.namespace.clone() {
        params.node.namespace = if ns.starts_with('/') { ns } else { format!("/{ns}") };
    }
    params.validate()?;
    let logging = ros.logging(&ff3d::node::ros::logger_name(&params));
    let stop = stop_on_signal()?;
    ff3d::node::ros::run_node(params, &ros.remaps, logging, stop)
}

fn main() {
    // Mesa's Vulkan loader prints "error: XDG_RUNTIME_DIR is invalid" on every adapter probe
    // without one (headless robots, CI); set before any thread starts.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
    // Output piped into a reader that quits early (`ff3d info … | head`): end quietly with
    // the shell's status for SIGPIPE instead of panicking in println!. `exit` is _exit,
    // async-signal-safe.
    // SAFETY: the handler only calls an async-signal-safe function.
    if let Err(e) = unsafe { signal_hook::low_level::register(signal_hook::consts::SIGPIPE, || signal_hook::low_level::exit(141)) } {
        eprintln!("warning: could not install the SIGPIPE handler: {e}");
    }
    if let Err(e) = run() {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    if matches!(cli.command, Command::Play { .. } | Command::Echo { .. }) && (cli.global.params_file.is_some() || !cli.global.params.is_empty()) {
        // They publish or print a topic as it is; silently ignoring the flags would mislead.
        bail!("play and echo take no parameters (-p / --params-file): play publishes the bag's topics as recorded (choose them with --topic), echo prints the topic it is given");
    }
    match &cli.command {
        Command::Node { ros_args } => return node_cmd(&cli.global, ros_args),
        Command::Play { bag, rate, looped, topics } => {
            let stop = stop_on_signal()?;
            let r = ff3d::node::ros::play(bag, *rate, *looped, topics, stop)?;
            eprintln!("published {} messages from {}", r.published, bag.display());
            for (what, n) in r.unknown_type.iter().map(|(k, n)| (format!("{k}: unknown type"), n)).chain(r.failed.iter().map(|(k, n)| (k.clone(), n))) {
                eprintln!("not published: {n} x {what}");
            }
            if let Some(e) = r.read_error {
                bail!("input bag is damaged; the messages before the damage were published: {e}");
            }
            return Ok(());
        }
        Command::Echo { topic, type_name, count, timeout, best_effort, transient_local } => {
            let wait = std::time::Duration::try_from_secs_f64(*timeout).map_err(|_| anyhow::anyhow!("--timeout must be a finite number of seconds >= 0, got {timeout}"))?;
            let r = ff3d::node::ros::echo(topic, type_name, *count, wait, !best_effort, *transient_local)?;
            let undecodable = match &r.first_error {
                Some(e) => format!("; {} did not decode as {type_name} (the first: {e})", r.undecodable),
                None => String::new(),
            };
            if r.printed < *count {
                bail!("{topic}: {} of {count} messages within {timeout} s{undecodable}", r.printed);
            }
            if r.undecodable > 0 {
                eprintln!("{topic}: {} messages printed{undecodable}", r.printed);
            }
            return Ok(());
        }
        _ => {}
    }
    let params = load_params(&cli.global)?;
    match cli.command {
        Command::Info { bag, json, dump } => info(&bag, json, dump.as_deref()),
        Command::Colorize { bag, out, json } => colorize_cmd(&bag, &out, &params, json),
        Command::Synth { out, scans, width, height } => synth(&out, &params, scans, width, height),
        Command::Sim { seed, views, out, scene, png, json } => sim_cmd(seed, views, &out, scene.as_deref(), png.as_deref(), &params, json),
        Command::Dataset { seeds, views, apple_views, out, scene } => dataset_cmd(&seeds, views, apple_views, &out, scene.as_deref(), &params),
        Command::ColorizeEval { seed, views, scene, json } => colorize_eval(seed, views, scene.as_deref(), &params, json),
        Command::Train { config, data, val, out, epochs, lr, batch, seed, no_occlusion, resume, decoder_blocks, decoder_from, generate_keep, assign_every_level, hidden_points, classes, init_from, centerness_target, json } => {
            // Training runs the scans of a batch on parallel threads (the CPU executor's sparse
            // ops are single-threaded). candle's own pool for element-wise ops takes one global
            // lock per op, so two scans calling it at once wait on each other: give training a
            // pool of one (1.7x faster steps on 2 cores); matrix products still use every core.
            // Set before the first candle op, while no other thread runs.
            if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
                std::env::set_var("CANDLE_NUM_THREADS", "1");
            }
            let start = match (resume, init_from) {
                (true, _) => TrainStart::Resume,
                (false, Some(p)) => TrainStart::InitFrom(p),
                (false, None) => TrainStart::Fresh,
            };
            train_cmd(&config, ConfigOverrides { decoder_blocks, decoder_from, generate_keep, hidden_points, classes }, &data, val.as_deref(), &out, epochs, lr, batch, seed, no_occlusion, centerness_target, assign_every_level, start, json)
        }
        Command::Eval { weights, data, png, json } => eval_cmd(&weights, &data, png.as_deref(), &params, json),
        Command::Weights { weights, png, json } => weights_cmd(&weights, png.as_deref(), json),
        Command::Bench(Bench::Detect { executor, config, weights, iterations, json }) => bench_detect(&executor, &config, weights.as_deref(), iterations, json),
        Command::Node { .. } | Command::Play { .. } | Command::Echo { .. } => unreachable!("handled before the parameters load"),
        Command::Replay { bag, out, outputs_only, json } => cli_pipeline::replay_cmd(&bag, out.as_deref(), !outputs_only, &params, json),
        Command::Nbv { input } => cli_pipeline::nbv_cmd(&input, &params),
        Command::Trial { trials, apples, views, scans_per_view, seed, oracle_detections, planners, coverage_views, scene, png, json } => {
            let run = cli_pipeline::TrialRun { trials, apples, views, scans_per_view, seed, oracle: oracle_detections, planners: &planners, coverage_views };
            cli_pipeline::trial_cmd(&run, scene.as_deref(), png.as_deref(), &params, json)
        }
        Command::Bench(Bench::Node { bag, passes, json }) => cli_pipeline::bench_node(&bag, passes, &params, json),
        Command::Bench(Bench::Nbv { gaussians, fruits, iterations, json }) => cli_pipeline::bench_nbv(gaussians, fruits, iterations, &params, json),
        Command::SimConfig => {
            println!("{}", serde_json::to_string_pretty(&ff3d::sim::scenario::SimConfig::default())?);
            Ok(())
        }
        Command::Bench(Bench::Sim { seed, json }) => bench_sim(seed, json),
        Command::Bench(Bench::Colorize { points, width, height, iterations, json }) => {
            bench_colorize(points, width, height, iterations, &params, json)
        }
        Command::Params { json } => {
            let entries = params.entries();
            if json {
                let map: serde_json::Map<String, serde_json::Value> =
                    entries.iter().map(|e| (e.name.clone(), serde_json::to_value(&e.value).unwrap_or_default())).collect();
                println!("{}", serde_json::Value::Object(map));
            } else {
                for e in entries {
                    println!("{:<32} {:<28} {}", e.name, serde_json::to_string(&e.value)?, e.description);
                }
            }
            Ok(())
        }
    }
}

fn progress_bar(label: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_style(indicatif::ProgressStyle::with_template("{spinner} {msg} {pos} messages ({per_sec})").expect("valid template"));
    bar.set_message(label.to_string());
    bar
}

/// Replaces every byte array named `data` by its length and CRC-32, keeping dumps small
/// and comparable with any decoder.
fn summarize_bytes(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(map) => {
            for (k, child) in map.iter_mut() {
                if k == "data" {
                    if let serde_json::Value::Array(items) = child {
                        let bytes: Vec<u8> = items.iter().map(|x| x.as_u64().unwrap_or(0) as u8).collect();
                        *child = serde_json::json!({ "len": bytes.len(), "crc32": crc32fast::hash(&bytes) });
                        continue;
                    }
                }
                summarize_bytes(child);
            }
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(summarize_bytes),
        _ => {}
    }
}

#[derive(Default, serde::Serialize)]
struct TopicSummary {
    topic: String,
    type_name: String,
    count: u64,
    first_ns: u64,
    last_ns: u64,
    rate_hz: f64,
    undecodable: u64,
}

fn info(path: &Path, json: bool, dump: Option<&Path>) -> Result<()> {
    use std::io::Write;
    if json && dump == Some(Path::new("-")) {
        // Both would go to stdout, and the summary would not be one JSON object there.
        bail!("--json and --dump - both write to stdout: dump to a file (--dump FILE) with --json");
    }
    let reader = BagReader::open(path)?;
    let (order, why) = reader.order();
    let mut topics: std::collections::BTreeMap<String, TopicSummary> = std::collections::BTreeMap::new();
    for c in reader.channels() {
        topics.insert(c.topic.clone(), TopicSummary { topic: c.topic.clone(), type_name: c.type_name.clone(), ..Default::default() });
    }
    let mut out: Option<Box<dyn Write>> = match dump {
        Some(p) if p == Path::new("-") => Some(Box::new(std::io::stdout().lock())),
        Some(p) => {
            ff3d::bag::ensure_not_input(path, p)?;
            Some(Box::new(std::io::BufWriter::new(std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?)))
        }
        None => None,
    };
    let mut read_error = None;
    let mut total = 0u64;
    for item in reader.messages(&[])? {
        let m = match item {
            Ok(m) => m,
            Err(e) => {
                read_error = Some(e.to_string());
                break;
            }
        };
        total += 1;
        let t = topics.entry(m.topic().to_string()).or_insert_with(|| TopicSummary {
            topic: m.topic().to_string(),
            type_name: m.channel.type_name.clone(),
            ..Default::default()
        });
        if t.count == 0 || m.log_time_ns < t.first_ns {
            t.first_ns = m.log_time_ns;
        }
        t.last_ns = t.last_ns.max(m.log_time_ns);
        t.count += 1;
        let decoded = msgs::decode_to_json(&m.channel.type_name, &m.data);
        if !matches!(decoded, Ok(Some(_))) {
            t.undecodable += 1;
        }
        if let Some(w) = out.as_mut() {
            let (msg, error) = match decoded {
                Ok(Some(mut v)) => {
                    summarize_bytes(&mut v);
                    (v, None)
                }
                Ok(None) => (serde_json::Value::Null, Some(format!("type {} not known to ff3d", m.channel.type_name))),
                Err(e) => (serde_json::Value::Null, Some(e.to_string())),
            };
            let line = serde_json::json!({
                "topic": m.topic(), "type": m.channel.type_name, "log_time": m.log_time_ns,
                "publish_time": m.publish_time_ns, "msg": msg, "error": error,
            });
            writeln!(w, "{line}")?;
        }
    }
    if let Some(mut w) = out {
        w.flush()?;
    }
    for t in topics.values_mut() {
        let span = (t.last_ns - t.first_ns) as f64 * 1e-9;
        t.rate_hz = if t.count > 1 && span > 0.0 { (t.count - 1) as f64 / span } else { 0.0 };
    }
    let first = topics.values().filter(|t| t.count > 0).map(|t| t.first_ns).min().unwrap_or(0);
    let last = topics.values().map(|t| t.last_ns).max().unwrap_or(0);
    if json {
        let v = serde_json::json!({
            "path": path.display().to_string(), "messages": total, "start_ns": first, "end_ns": last,
            "duration_s": (last.saturating_sub(first)) as f64 * 1e-9,
            "order": format!("{order:?}"), "order_note": why, "read_error": read_error,
            "topics": topics.values().collect::<Vec<_>>(),
        });
        if dump != Some(Path::new("-")) {
            println!("{v}");
        }
    } else if dump != Some(Path::new("-")) {
        println!("bag:      {}", path.display());
        println!("messages: {total}");
        println!("time:     {:.6} .. {:.6} s ({:.3} s)", first as f64 * 1e-9, last as f64 * 1e-9, (last.saturating_sub(first)) as f64 * 1e-9);
        if let Some(why) = why {
            println!("order:    file order ({why})");
        }
        println!("{:<34} {:<36} {:>8} {:>10}", "topic", "type", "count", "rate (Hz)");
        for t in topics.values() {
            println!("{:<34} {:<36} {:>8} {:>10.2}", t.topic, t.type_name, t.count, t.rate_hz);
            if t.undecodable > 0 {
                println!("    {} message(s) ff3d cannot decode", t.undecodable);
            }
        }
    }
    if let Some(e) = read_error {
        bail!("bag is damaged; {total} message(s) read before: {e}");
    }
    Ok(())
}

fn colorize_cmd(input: &Path, output: &Path, params: &Params, json: bool) -> Result<()> {
    let bar = progress_bar("colorizing");
    if json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let started = Instant::now();
    let report = ff3d::pipeline::colorize_bag(input, output, params, |n| bar.set_position(n))?;
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    if json {
        let mut v = serde_json::to_value(&report)?;
        v["seconds"] = serde_json::json!(seconds);
        v["output"] = serde_json::json!(output.display().to_string());
        println!("{v}");
    } else {
        let p = &report.points;
        println!("wrote {} ({} messages, {} coloured clouds) in {seconds:.2} s", output.display(), report.messages_out, report.clouds_colored);
        println!("points: {} in, {} coloured, {} behind the camera, {} outside the image, {} hidden (parallax), {} non-finite",
            p.input, p.colored, p.behind, p.outside, p.occluded, report.non_finite_points);
        let s = &report.sync;
        println!(
            "sync:   {} matched ({} without a pose); dropped: {} without image, {} without pose, {} late, {} over queue; {} time resets",
            s.matched, s.matched_without_pose, s.no_image, s.no_pose, s.late, s.queue_full, report.time_resets
        );
        if report.recorded_outputs > 0 {
            println!("note:   {} message(s) of an earlier run's coloured clouds copied under {}/…", report.recorded_outputs, ff3d::node::replay::RECORDED_PREFIX);
        }
        if let Some(frames) = report.camera_frame_mismatch_frames.as_deref() {
            println!("note:   {} scan(s) with the image in another frame than CameraInfo ({frames}): the image's used", report.camera_frame_mismatch);
        }
        if report.extrinsic_from_params > 0 {
            println!("note:   {} cloud(s) used the extrinsic parameters ({} had no transform: {})", report.extrinsic_from_params, params.resolve_topic(&params.topics.tf_static), report.extrinsic_from_params_reason.as_deref().unwrap_or(""));
        }
        for (what, n) in &report.rejected {
            println!("rejected {n}x {what}");
        }
        for w in report.image_transport_hint.iter().chain(&report.missing_inputs) {
            println!("warning: {w}");
        }
    }
    if let Some(e) = &report.read_error {
        bail!("input bag is damaged; everything before the damage was processed: {e}");
    }
    Ok(())
}

/// The analytic scene's image size, bounded as the simulator's camera is.
fn check_image_size(width: u32, height: u32) -> Result<()> {
    if !(1..=8192).contains(&width) || !(1..=8192).contains(&height) {
        bail!("--width and --height must be 1 to 8192, got {width} x {height}");
    }
    Ok(())
}

fn synth(out: &Path, params: &Params, scans: u32, width: u32, height: u32) -> Result<()> {
    check_image_size(width, height)?;
    if scans == 0 {
        bail!("--scans must be at least 1");
    }
    let mut writer = BagWriter::create(out)?;
    let mut scene = BoardScene::new(width, height);
    let start_ns = 1_700_000_000_000_000_000u64;
    let t_camera_lidar = scene.t_camera_lidar();
    let tf = TFMessage {
        transforms: vec![TransformStamped {
            header: Header::new(Time::from_nanos(start_ns), &params.frames.camera),
            child_frame_id: params.frames.lidar.clone(),
            transform: iso_to_transform(&t_camera_lidar),
        }],
    };
    let topics = params.input_topics();
    writer.write(&topics.tf_static, QosKind::Latched, start_ns, &tf)?;
    // The camera looks along base +x from 0.5 m up: optical z = base x, x = -y, y = -z.
    let t_base_camera = ff3d::geometry::iso_from_parts([0.0, 0.0, 0.5], [-0.5, 0.5, -0.5, 0.5])?;
    for i in 0..scans {
        scene.board_x = -0.05 + 0.02 * i as f64;
        let t = start_ns + 10_000_000 + i as u64 * 100_000_000;
        let stamp = Time::from_nanos(t);
        let image = scene.render();
        let (points, _) = scene.lidar_scan(240, 135, 0.62, 0.36);
        let info = scene.camera.to_camera_info(Header::new(stamp, &params.frames.camera));
        writer.write(&topics.camera_info, QosKind::Reliable, t, &info)?;
        ff3d::sim::output::write_camera_image(&mut writer, params, t + 1_000_000, &image, Header::new(stamp, &params.frames.camera))?;
        writer.write(&topics.camera_pose, QosKind::Reliable, t + 1_000_000, &PoseStamped { header: Header::new(stamp, &params.frames.base), pose: iso_to_pose(&t_base_camera) })?;
        let cloud = build_cloud(Header::new(stamp, &params.frames.lidar), &points, Some(&vec![1.0; points.len()]), None);
        writer.write(&topics.lidar, QosKind::SensorData, t + 2_000_000, &cloud)?;
    }
    let n = writer.message_count();
    writer.finish()?;
    println!("wrote {} ({n} messages, {scans} scans)", out.display());
    Ok(())
}

/// The baseline: transform and project each point with nalgebra f64 and take its pixel,
/// with no occlusion test — the least any colorizer does.
fn colorize_baseline(points: &[[f32; 3]], t: &ff3d::geometry::Iso, cam: &ff3d::sensor::camera::CameraModel, img: &ff3d::sensor::image::RgbImage) -> usize {
    let mut n = 0;
    for p in points {
        let c = t * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        if let Some((u, v)) = cam.project([c.x, c.y, c.z], 0.05) {
            if let Some((x, y)) = cam.pixel_of(u, v) {
                n += img.pixel(x, y)[0] as usize & 1;
            }
        }
    }
    n
}

fn bench_colorize(points: usize, width: u32, height: u32, iterations: u32, params: &Params, json: bool) -> Result<()> {
    if points == 0 || iterations == 0 {
        bail!("--points and --iterations must be at least 1");
    }
    check_image_size(width, height)?;
    let scene = BoardScene::new(width, height);
    let image = scene.render();
    let aspect = height as f64 / width as f64;
    let cols = ((points as f64 / aspect).sqrt()).ceil() as usize;
    let rows = points.div_ceil(cols);
    let (mut cloud, _) = scene.lidar_scan(cols, rows, 0.62, 0.62 * aspect);
    cloud.truncate(points);
    let t = scene.t_camera_lidar();
    let cparams: ColorizeParams = params.colorize.to_colorize();
    // Median of per-iteration times: robust to the other tenants of a shared machine.
    let time = |f: &mut dyn FnMut()| {
        f();
        let mut samples: Vec<f64> = (0..iterations)
            .map(|_| {
                let start = Instant::now();
                f();
                start.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        samples.sort_by(f64::total_cmp);
        samples[samples.len() / 2]
    };
    let mut stats = None;
    let mut colorizer = ff3d::sensor::colorize::Colorizer::default();
    let mut colored = ff3d::sensor::colorize::ColoredPoints::default();
    let ms = time(&mut || stats = Some(colorizer.run_into(&cloud, &t, &scene.camera, &image, &cparams, &mut colored).expect("bench scene is consistent")));
    let mut sink = 0;
    let baseline_ms = time(&mut || sink += colorize_baseline(&cloud, &t, &scene.camera, &image));
    std::hint::black_box(sink);
    let stats = stats.expect("ran");
    let points_per_s = cloud.len() as f64 / (ms * 1e-3);
    if json {
        println!("{}", serde_json::json!({
            "bench": "colorize", "points": cloud.len(), "width": width, "height": height, "iterations": iterations,
            "ms_per_frame_median": ms, "points_per_s": points_per_s, "baseline": "project-only (nalgebra f64, no occlusion test)",
            "baseline_ms_per_frame_median": baseline_ms, "ratio_vs_baseline": ms / baseline_ms, "stats": stats, "threads": 1,
        }));
    } else {
        println!("colorize: {} points, {width}x{height} rgb8, {iterations} iterations, one thread", cloud.len());
        println!("  ff3d colorize (with occlusion test): {ms:8.3} ms/frame (median)  {:.1} M points/s", points_per_s / 1e6);
        println!("  baseline (project only, no test):   {baseline_ms:8.3} ms/frame");
        println!("  ratio ff3d / baseline:               {:8.2}", ms / baseline_ms);
        println!("  points: {} coloured, {} hidden, {} outside", stats.colored, stats.occluded, stats.outside);
    }
    Ok(())
}

fn count_bar(len: u64, label: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} ({elapsed})").expect("valid template").progress_chars("=> "));
    bar.set_message(label.to_string());
    bar
}

fn sim_cmd(seed: u64, views: usize, out: &Path, scene: Option<&Path>, png: Option<&Path>, params: &Params, json: bool) -> Result<()> {
    use ff3d::sim::scenario::{load_config, Session};
    if views == 0 {
        bail!("--views must be at least 1");
    }
    let config = load_config(scene).map_err(anyhow::Error::msg)?;
    let started = Instant::now();
    let session = Session::new(&config, seed).map_err(anyhow::Error::msg)?;
    let bar = count_bar(views as u64, "simulating views");
    if json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let views_out = session.run_scan_path(views, |n| bar.set_position(n as u64)).map_err(anyhow::Error::msg)?;
    bar.finish_and_clear();
    let messages = ff3d::sim::output::write_bag(&session, &views_out, params, out)?;
    if let Some(dir) = png {
        for v in &views_out {
            ff3d::sim::output::write_pictures(dir, &session, v, params).map_err(anyhow::Error::msg)?;
        }
    }
    let summary: Vec<_> = views_out
        .iter()
        .map(|v| {
            let visible = v.truth.iter().filter(|t| t.visible).count();
            let heavy = v.truth.iter().filter(|t| t.occlusion > 0.5).count();
            serde_json::json!({ "view": v.index, "lidar_points": v.lidar.points.len(), "apples_visible": visible,
                "apples_over_half_occluded": heavy, "joints": v.joints, "exposure": v.exposure,
                "apples": v.truth })
        })
        .collect();
    let seconds = started.elapsed().as_secs_f64();
    if json {
        println!("{}", serde_json::json!({ "out": out.display().to_string(), "seed": seed, "messages": messages, "seconds": seconds,
            "apples": session.scene.apples.len(), "views": summary }));
    } else {
        println!("wrote {} ({messages} messages; seed {seed}, {} apples, {views} views) in {seconds:.1} s", out.display(), session.scene.apples.len());
        println!("{:>4} {:>8} {:>8} {:>10}  joints (rad)", "view", "points", "visible", "occl>0.5");
        for (v, s) in views_out.iter().zip(&summary) {
            println!("{:>4} {:>8} {:>8} {:>10}  {:?}", v.index, v.lidar.points.len(), s["apples_visible"], s["apples_over_half_occluded"],
                v.joints.iter().map(|q| (q * 1000.0).round() / 1000.0).collect::<Vec<_>>());
        }
        if let Some(dir) = png {
            println!("pictures in {}", dir.display());
        }
    }
    Ok(())
}

fn parse_seed_range(s: &str) -> Result<std::ops::Range<u64>> {
    let (a, b) = s.split_once("..").with_context(|| format!("--seeds '{s}' is not of the form A..B"))?;
    let (a, b): (u64, u64) = (a.trim().parse().context("--seeds start")?, b.trim().parse().context("--seeds end")?);
    if b <= a {
        bail!("--seeds {a}..{b} is empty");
    }
    Ok(a..b)
}

fn dataset_cmd(seeds: &str, views: usize, apple_views: usize, out: &Path, scene: Option<&Path>, params: &Params) -> Result<()> {
    use ff3d::sim::scenario::{load_config, Session};
    use rand::SeedableRng;
    let range = parse_seed_range(seeds)?;
    if views + apple_views == 0 {
        bail!("--views and --apple-views are both 0: the dataset would have no scan");
    }
    let config = load_config(scene).map_err(anyhow::Error::msg)?;
    let nbv = params.nbv.to_nbv()?;
    let scans_dir = out.join("scans");
    std::fs::create_dir_all(&scans_dir).with_context(|| format!("creating {}", scans_dir.display()))?;
    let bar = count_bar((range.end - range.start) * (views + apple_views) as u64, "simulating scans");
    let mut index = Vec::new();
    let mut apple_views_unreached = 0usize;
    // The index is rewritten (whole, by rename) after every seed, so a run stopped part-way
    // leaves a dataset of the seeds it finished (`seeds_done`, `complete` false).
    let write_index = |index: &[serde_json::Value], seeds_done: u64, complete: bool| -> Result<()> {
        let meta = serde_json::json!({
            "format": "ff3d-dataset-1",
            "frame": params.frames.camera,
            "point_layout": "float32 little-endian x, y, z, r, g, b per point; xyz in m in the camera optical frame; rgb in 0..1",
            "label_layout": "NAME.json: boxes [{class, center [x,y,z], size [dx,dy,dz], diameter, occlusion, num_points, hidden_points}] in the same frame",
            "hidden_layout": "NAME.hidden.bin: float32 little-endian x, y, z per point (camera optical frame) of the returns inside the image the camera could not see; read by models trained with train --hidden-points",
            "seeds": [range.start, range.end],
            "seeds_done": [range.start, seeds_done],
            "complete": complete,
            "views_per_seed": views,
            "apple_views_per_seed": apple_views,
            "colorize": params.colorize.record(), // ff3d::params::TRAINING_COLORIZE_KEY
            // `compressed`: the renders went through JPEG at quality 95 before colouring.
            "image_transport": params.topics.image_transport,
            "sim_config": config,
            "scans": index,
        });
        let (path, tmp) = (out.join("index.json"), out.join("index.json.tmp"));
        std::fs::write(&tmp, serde_json::to_string_pretty(&meta)?).with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, &path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
        Ok(())
    };
    for seed in range.clone() {
        let session = Session::new(&config, seed).map_err(anyhow::Error::msg)?;
        let mut vs: Vec<(&str, _)> = session.run_scan_path(views, |_| bar.inc(1)).map_err(anyhow::Error::msg)?.into_iter().map(|v| ("arc", v)).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0xA991E_u64);
        let mut joints = vs.last().map_or(ff3d::nbv::ur5::HOME, |(_, v)| v.joints);
        for k in 0..apple_views {
            match ff3d::trial::apple_view(&session, &joints, &nbv, &mut rng) {
                Some(q) => {
                    joints = q;
                    vs.push(("apple", session.simulate_view(views + k, q).map_err(anyhow::Error::msg)?));
                }
                None => apple_views_unreached += 1,
            }
            bar.inc(1);
        }
        for (kind, v) in &vs {
            let name = format!("s{seed:05}_v{}", v.index);
            let points = ff3d::sim::output::write_training_scan(&scans_dir, &name, &session, v, params)?;
            index.push(serde_json::json!({ "name": name, "seed": seed, "view": v.index, "kind": kind, "points": points,
                "apples": v.truth.iter().filter(|t| t.lidar_points > 0).count() }));
        }
        write_index(&index, seed + 1, seed + 1 == range.end)?;
    }
    bar.finish_and_clear();
    if apple_views_unreached > 0 {
        eprintln!("{apple_views_unreached} apple views found no reachable pose in 500 draws and were left out");
    }
    println!("wrote {} scans to {}", index.len(), out.display());
    Ok(())
}

fn bench_sim(seed: u64, json: bool) -> Result<()> {
    use ff3d::sim::scenario::{SimConfig, Session};
    let config = SimConfig::default();
    let t0 = Instant::now();
    let session = Session::new(&config, seed).map_err(anyhow::Error::msg)?;
    let build_s = t0.elapsed().as_secs_f64();
    let pose = session.scan_path(1)[0];
    let joints = session.reach(&pose, &ff3d::nbv::ur5::HOME).context("bench view unreachable")?;
    let t1 = Instant::now();
    let view = session.simulate_view(0, joints).map_err(anyhow::Error::msg)?;
    let scan_s = t1.elapsed().as_secs_f64();
    // Baseline: the same rays against every primitive, on a sample, scaled per ray.
    let rays = (view.lidar.points.len() + (session.camera.width * session.camera.height) as usize) as f64;
    let origin = nalgebra::Point3::from(view.t_base_camera.translation.vector).cast::<f32>();
    let sample = 2000;
    let dirs: Vec<_> = (0..sample)
        .map(|i| {
            let (u, v) = ((i * 37 % session.camera.width as usize) as f64, (i * 13 % session.camera.height as usize) as f64);
            (view.t_base_camera.rotation * ff3d::sim::sensors::pixel_ray(&session.camera, u, v)).cast::<f32>()
        })
        .collect();
    let t2 = Instant::now();
    let mut agree = 0;
    for d in &dirs {
        let (brute, bvh) = (session.scene.world.cast_brute_force(origin, *d, 30.0), session.scene.world.cast(origin, *d, 30.0));
        // Two surfaces at the same distance (touching leaves) may resolve either way.
        agree += usize::from(match (brute, bvh) {
            (Some(a), Some(b)) => a.primitive == b.primitive || (a.t - b.t).abs() < 1e-5,
            (a, b) => a.is_none() && b.is_none(),
        });
    }
    let per_ray_brute = t2.elapsed().as_secs_f64() / sample as f64;
    let brute_s = per_ray_brute * rays;
    let threads = rayon::current_num_threads();
    if json {
        println!("{}", serde_json::json!({ "bench": "sim", "seed": seed, "primitives": session.scene.world.primitives.len(),
            "lidar_points": view.lidar.points.len(), "image": [session.camera.width, session.camera.height], "threads": threads,
            "scene_build_s": build_s, "scan_s": scan_s, "baseline": "brute-force ray casting (no BVH), extrapolated from 2000 rays",
            "baseline_scan_s": brute_s, "ratio_vs_baseline": scan_s / brute_s, "bvh_agrees_with_brute_force": agree == sample, "rays_agreeing": agree }));
    } else {
        println!("sim: seed {seed}, {} primitives, {} Lidar points + {}x{} image, {threads} threads", session.scene.world.primitives.len(),
            view.lidar.points.len(), session.camera.width, session.camera.height);
        println!("  scene build:                 {build_s:8.3} s");
        println!("  one scan (BVH, rayon):       {scan_s:8.3} s");
        println!("  baseline (brute force, est): {brute_s:8.3} s  (one thread, from {sample} rays; {agree}/{sample} same hits or hits at the same distance)");
        println!("  ratio scan / baseline:       {:8.4}", scan_s / brute_s);
    }
    Ok(())
}

/// Colorization scored against the render: a point is visible when the pixel it projects to
/// shows its own surface; a kept point is wrong when the pixel shows another surface.
fn colorize_eval(seed: u64, views: usize, scene: Option<&Path>, params: &Params, json: bool) -> Result<()> {
    use ff3d::sim::scenario::{load_config, Session};
    use ff3d::sim::sensors::NO_PRIMITIVE;
    use ff3d::sim::world::Kind;
    if views == 0 {
        bail!("--views must be at least 1");
    }
    let config = load_config(scene).map_err(anyhow::Error::msg)?;
    let session = Session::new(&config, seed).map_err(anyhow::Error::msg)?;
    let vs = session.run_scan_path(views, |_| {}).map_err(anyhow::Error::msg)?;
    let is_apple = |prim: u32| prim != NO_PRIMITIVE && matches!(session.scene.world.primitives[prim as usize].kind, Kind::Apple(_));
    let (mut visible, mut visible_kept, mut kept, mut kept_wrong, mut apple_kept, mut apple_wrong, mut other_as_apple) = (0u64, 0u64, 0u64, 0u64, 0u64, 0u64, 0u64);
    let w = session.camera.width as usize;
    for v in &vs {
        let (colored, _) = ff3d::sim::output::colorize_view(&session, v, params);
        let mut keep = vec![false; v.lidar.points.len()];
        colored.source_index.iter().for_each(|i| keep[*i as usize] = true);
        for (i, p) in v.lidar.points.iter().enumerate() {
            let q = session.t_camera_lidar_published * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let Some((x, y)) = session.camera.project([q.x, q.y, q.z], params.colorize.min_depth_m).and_then(|(u, v)| session.camera.pixel_of(u, v)) else { continue };
            let shown = v.render.primitive[y as usize * w + x as usize];
            let own = v.lidar.primitive[i].unwrap_or(NO_PRIMITIVE);
            if shown == own {
                visible += 1;
                visible_kept += u64::from(keep[i]);
            }
            if keep[i] {
                kept += 1;
                kept_wrong += u64::from(shown != own);
                if is_apple(own) {
                    apple_kept += 1;
                    apple_wrong += u64::from(shown != own);
                } else if is_apple(shown) {
                    other_as_apple += 1;
                }
            }
        }
    }
    let pct = |a: u64, b: u64| if b == 0 { 0.0 } else { 100.0 * a as f64 / b as f64 };
    let v = serde_json::json!({
        "seed": seed, "views": views, "depth_tolerance_m": params.colorize.depth_tolerance_m, "zbuffer_cell_px": params.colorize.zbuffer_cell_px,
        "occlusion_test": params.colorize.occlusion_test,
        "visible_points": visible, "visible_kept_pct": pct(visible_kept, visible),
        "kept_points": kept, "kept_wrong_surface_pct": pct(kept_wrong, kept),
        "apple_points_kept": apple_kept, "apple_points_wrong_colour_pct": pct(apple_wrong, apple_kept),
        "other_points_with_apple_colour": other_as_apple,
    });
    if json {
        println!("{v}");
    } else {
        println!("colorization against simulator truth (seed {seed}, {views} views, tolerance {} m, cell {} px)", params.colorize.depth_tolerance_m, params.colorize.zbuffer_cell_px);
        println!("  visible points kept:              {:6.1} %  of {visible}", pct(visible_kept, visible));
        println!("  kept points showing another surface: {:6.1} %  of {kept}", pct(kept_wrong, kept));
        println!("  apple points with a non-apple colour: {:6.1} %  of {apple_kept}", pct(apple_wrong, apple_kept));
        println!("  other points with an apple's colour:  {other_as_apple}");
    }
    Ok(())
}

/// A dataset as `config`'s model takes it (its classes; the hidden points when it takes them).
fn load_set(dir: &Path, config: &ff3d::model::ModelConfig) -> Result<Vec<ff3d::train::data::Scan>> {
    let names = ff3d::train::data::list_scans(dir).map_err(anyhow::Error::msg)?;
    if ff3d::train::data::dataset_complete(dir).map_err(anyhow::Error::msg)? == Some(false) {
        eprintln!("warning: {}: index.json says the dataset is not complete (ff3d dataset still writing it, or stopped part-way: its seeds_done)", dir.display());
    }
    let bar = count_bar(names.len() as u64, &format!("loading {}", dir.display()));
    let scans = names
        .iter()
        .map(|n| {
            bar.inc(1);
            ff3d::train::data::load_scan(dir, n, config).map_err(anyhow::Error::msg)
        })
        .collect::<Result<Vec<_>>>()?;
    bar.finish_and_clear();
    if scans.is_empty() {
        bail!("{}: the dataset has no scans", dir.display());
    }
    let left_out: usize = scans.iter().map(|s| s.left_out).sum();
    if left_out > 0 {
        let in_scans = scans.iter().filter(|s| s.left_out > 0).count();
        eprintln!("warning: {}: {left_out} points left out of {in_scans} scans (a NaN or infinite coordinate or colour, or farther than the voxel grid reaches)", dir.display());
    }
    let sum = |f: fn(&ff3d::train::data::Scan) -> usize| scans.iter().map(f).sum::<usize>();
    let (estimated, unknown, differ) = (sum(|s| s.occlusion_estimated), sum(|s| s.occlusion_unknown), sum(|s| s.label_points_differ));
    if estimated > 0 {
        eprintln!("note: {}: {estimated} boxes have no occlusion label: estimated from the scan's points and the label's camera (the paper's voxel estimate)", dir.display());
    }
    if unknown > 0 {
        eprintln!("warning: {}: {unknown} boxes have no occlusion label and no camera (or a fruit behind it) to estimate it from: training them needs --no-occlusion", dir.display());
    }
    if differ > 0 {
        eprintln!("warning: {}: {differ} boxes' num_points differ from the points the loaded scan holds within them (evaluation's \"difficult\" rule uses the loaded points)", dir.display());
    }
    let empty = scans.iter().filter(|s| s.xyz.is_empty() && !s.boxes.is_empty()).count();
    if empty > 0 {
        eprintln!("warning: {}: {empty} scans with labelled fruit have no points", dir.display());
    }
    Ok(scans)
}

enum TrainStart {
    Fresh,
    Resume,
    InitFrom(PathBuf),
}

/// The training settings a checkpoint records and `--resume` must be given alike: provenance
/// key, flag, value.
fn train_recipe(lr: f64, batch: usize, seed: u64, no_occlusion: bool, quality: ff3d::train::loss::QualityTarget, assign_every_level: bool) -> Vec<(&'static str, &'static str, String)> {
    vec![
        ("lr", "--lr", lr.to_string()),
        ("batch", "--batch", batch.to_string()),
        ("seed", "--seed", seed.to_string()),
        ("occlusion_loss", "--no-occlusion", (!no_occlusion).to_string()),
        ("centerness_target", "--centerness-target", format!("{quality:?}").to_lowercase()),
        ("assign_every_level", "--assign-every-level", assign_every_level.to_string()),
    ]
}

/// The optimiser state saved beside a checkpoint, when it is there and belongs to these
/// weights; otherwise a warning says the moments restart from zero.
fn resumed_optimizer_state(checkpoint: &Path, w: &ff3d::model::weights::Weights) -> Option<ff3d::train::optim::AdamWState> {
    use ff3d::train::optim::{pending_path, state_path, AdamWState};
    let path = state_path(checkpoint);
    let fingerprint = w.fingerprint();
    let taken = |state: AdamWState, from: &Path| {
        eprintln!("--resume: AdamW's moments and step count ({}) from {}", state.step, from.display());
        Some(state)
    };
    let main = match AdamWState::load(&path) {
        Ok(state) if state.weights_crc32 == fingerprint => return taken(state, &path),
        other => other,
    };
    // A run stopped after a checkpoint was renamed and before its state was leaves the state
    // pending: read only when the main file is not the checkpoint's.
    let pending = pending_path(&path);
    if let Ok(state) = AdamWState::load(&pending) {
        if state.weights_crc32 == fingerprint {
            return taken(state, &pending);
        }
    }
    let why = match main {
        Ok(_) => format!("{} was saved with other weights than {} (a run stopped between writing the two)", path.display(), checkpoint.display()),
        Err(_) if !path.exists() => format!("no optimiser state beside the checkpoint ({})", path.display()),
        Err(e) => e,
    };
    eprintln!("warning: {why}: AdamW's moments restart from zero, so this run takes other steps than one that was not stopped would");
    None
}

/// An earlier file's commands and per-epoch history, carried into a file made from it.
fn carry_history(w: &ff3d::model::weights::Weights, this_command: &str, provenance: &mut std::collections::BTreeMap<String, String>) {
    let before = w.provenance.get("command").cloned().unwrap_or_default();
    provenance.insert("command".into(), format!("{before} && {this_command}"));
    let mut earlier = w.provenance.get("history_before_resume").cloned().unwrap_or_default();
    if let Some(h) = w.provenance.get("history") {
        earlier = if earlier.is_empty() { h.clone() } else { format!("{earlier}\n{h}") };
    }
    provenance.insert("history_before_resume".into(), earlier);
}

/// Decoder settings given on the command line; those not given come from the config, or on
/// `--resume` from the checkpoint.
struct ConfigOverrides {
    decoder_blocks: Option<usize>,
    decoder_from: Option<usize>,
    generate_keep: Option<usize>,
    hidden_points: bool,
    classes: Option<Vec<String>>,
}

impl ConfigOverrides {
    fn apply(&self, config: &mut ff3d::model::ModelConfig, base: &ff3d::model::ModelConfig) {
        config.decoder_blocks = self.decoder_blocks.unwrap_or(base.decoder_blocks);
        config.decoder_from = self.decoder_from.unwrap_or(base.decoder_from);
        config.generate_keep = self.generate_keep.unwrap_or(base.generate_keep);
        config.hidden_points_rgb = if self.hidden_points { Some(ff3d::model::config::HIDDEN_POINT_RGB) } else { base.hidden_points_rgb };
        config.classes = self.classes.clone().unwrap_or_else(|| base.classes.clone());
    }
}

#[allow(clippy::too_many_arguments)]
fn train_cmd(config: &str, overrides: ConfigOverrides, data: &Path, val: Option<&Path>, out: &Path, epochs: usize, lr: f64, batch: usize, seed: u64, no_occlusion: bool, quality: ff3d::train::loss::QualityTarget, assign_every_level: bool, start: TrainStart, json: bool) -> Result<()> {
    use ff3d::infer::cpu::CpuModel;
    use ff3d::model::weights::Weights;
    use ff3d::model::ModelConfig;
    if epochs == 0 {
        bail!("--epochs must be at least 1 (the total, a resumed run's earlier epochs included)");
    }
    if !(lr > 0.0 && lr.is_finite()) {
        bail!("--lr must be a finite number above 0, got {lr}");
    }
    if batch == 0 {
        bail!("--batch must be at least 1");
    }
    let mut model_config = ModelConfig::by_name(config).with_context(|| format!("--config '{config}': expected compact or paper"))?;
    let named = model_config.clone();
    overrides.apply(&mut model_config, &named);
    model_config.validate().map_err(|e| anyhow::anyhow!("--config {config}: {e}"))?;
    let mut provenance = std::collections::BTreeMap::new();
    let this_command = std::env::args().collect::<Vec<_>>().join(" ");
    let mut resumed_train_scans = None;
    let mut resumed_set_crc = None;
    let mut optimizer_state = None;
    let (model, start_epoch) = if let TrainStart::Resume = start {
        let w = Weights::load(out)?;
        resumed_train_scans = w.provenance.get("train_scans").cloned();
        resumed_set_crc = w.provenance.get("train_set_crc32").cloned();
        overrides.apply(&mut model_config, &w.config);
        if w.config != model_config {
            bail!("{}: the checkpoint is a '{}' model ({}), not the '{config}' model asked for ({})", out.display(), w.config.name, serde_json::to_string(&w.config)?, serde_json::to_string(&model_config)?);
        }
        let done: usize = w.provenance.get("epochs_done").and_then(|v| v.parse().ok()).unwrap_or(0);
        if done >= epochs {
            bail!("{}: the checkpoint has {done} epochs done; --epochs {epochs} leaves nothing to train", out.display());
        }
        // A resumed run goes on with the checkpoint's recipe: one flag that differs would
        // make a hybrid model whose file names only the last recipe.
        let asked = train_recipe(lr, batch, seed, no_occlusion, quality, assign_every_level);
        let differs: Vec<String> = asked
            .iter()
            .filter_map(|(key, flag, value)| w.provenance.get(*key).filter(|recorded| *recorded != value).map(|recorded| format!("{flag}: the checkpoint's {recorded}, this command's {value}")))
            .collect();
        if !differs.is_empty() {
            bail!("{}: --resume goes on with the checkpoint's recipe; give the same flags ({})", out.display(), differs.join("; "));
        }
        // The learning-rate schedule follows --epochs: a new total that moves a step into the
        // epochs done trains the rest on a schedule no uninterrupted run takes.
        if let Some(before) = w.provenance.get("epochs").and_then(|v| v.parse::<usize>().ok()) {
            let steps = ff3d::train::trainer::TrainOptions::default().lr_steps;
            let lr = ff3d::train::trainer::lr_factor;
            if (0..done).any(|e| lr(e, before, steps) != lr(e, epochs, steps)) {
                eprintln!("warning: {}: the {done} epochs done ran the learning-rate schedule of {before} epochs, which --epochs {epochs} would not give them: the run goes on, unlike any uninterrupted {epochs}-epoch run", out.display());
            }
        }
        // The file records how it was made: every command in order and the earlier epochs.
        carry_history(&w, &this_command, &mut provenance);
        optimizer_state = resumed_optimizer_state(out, &w);
        (CpuModel::from_weights(&w)?, done)
    } else if let TrainStart::InitFrom(path) = &start {
        let w = Weights::load(path)?;
        // Growing a model: the same architecture but for decoder blocks, generation pruning
        // and finer head levels. The hidden points may be added too (the input layer is the
        // same); without --hidden-points the file's setting is kept.
        if !overrides.hidden_points {
            model_config.hidden_points_rgb = w.config.hidden_points_rgb;
        }
        if overrides.classes.is_none() {
            model_config.classes = w.config.classes.clone();
        }
        let grown = ModelConfig { decoder_blocks: model_config.decoder_blocks, decoder_from: model_config.decoder_from, generate_keep: model_config.generate_keep, hidden_points_rgb: model_config.hidden_points_rgb, classes: model_config.classes.clone(), ..w.config.clone() };
        if grown != model_config || model_config.decoder_from > w.config.decoder_from {
            bail!("--init-from {}: a '{}' model with other settings than '{config}' (only decoder_blocks, generate_keep, the hidden points, the classes and a finer decoder_from may differ)", path.display(), w.config.name);
        }
        let fresh = CpuModel::new(&model_config, seed).map_err(anyhow::Error::msg)?.to_weights(Default::default())?;
        let (init, copied, new) = ff3d::model::weights::init_from(fresh, &w);
        eprintln!("--init-from {}: {copied} tensors copied, {} new ({})", path.display(), new.len(), if new.is_empty() { "none".to_string() } else { new.join(", ") });
        carry_history(&w, &this_command, &mut provenance);
        (CpuModel::from_weights(&init)?, 0)
    } else {
        provenance.insert("command".into(), this_command);
        (CpuModel::new(&model_config, seed).map_err(anyhow::Error::msg)?, 0)
    };
    let train_set = load_set(data, &model_config)?;
    if let Some(recorded) = resumed_train_scans.filter(|n| *n != train_set.len().to_string()) {
        bail!("{}: --resume goes on with the checkpoint's training set of {recorded} scans; {} has {}", out.display(), data.display(), train_set.len());
    }
    let set_crc = format!("{:08x}", ff3d::train::data::set_fingerprint(&train_set));
    if let Some(recorded) = resumed_set_crc.filter(|c| *c != set_crc) {
        bail!("{}: --resume goes on with the checkpoint's training set; {} has as many scans but other contents (CRC-32 {set_crc}, the checkpoint's {recorded}: a scan, label or point changed)", out.display(), data.display());
    }
    let unlabelled: usize = train_set.iter().map(|s| s.occlusion_unknown).sum();
    if unlabelled > 0 && !no_occlusion {
        bail!("{}: {unlabelled} boxes have no occlusion label and no camera to estimate it from; the occlusion loss needs one: label them, add the scan's camera to its labels, or train with --no-occlusion", data.display());
    }
    let val_set = match val {
        Some(v) => load_set(v, &model_config)?,
        None => Vec::new(),
    };
    let opts = ff3d::train::trainer::TrainOptions { epochs, lr, batch, seed, with_occlusion: !no_occlusion, quality, assign: ff3d::train::assign::AssignParams { every_level: assign_every_level, ..Default::default() }, ..Default::default() };
    provenance.insert("train_scans".into(), train_set.len().to_string());
    provenance.insert("train_set_crc32".into(), set_crc);
    provenance.insert("epochs".into(), epochs.to_string());
    // How the training clouds were coloured, so a run that colours otherwise can say so.
    if let Some(c) = ff3d::train::data::dataset_colorize(data).map_err(anyhow::Error::msg)? {
        provenance.insert(ff3d::params::TRAINING_COLORIZE_KEY.into(), c.to_string());
    }
    for (key, _, value) in train_recipe(lr, batch, seed, no_occlusion, quality, assign_every_level) {
        provenance.insert(key.into(), value);
    }
    let steps = train_set.len().div_ceil(opts.batch);
    let bar = indicatif::ProgressBar::new(((epochs.saturating_sub(start_epoch)) * steps) as u64);
    bar.set_style(indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} steps ({elapsed}, eta {eta})").expect("valid template").progress_chars("=> "));
    if json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let started = Instant::now();
    let curve_path = out.with_extension("loss.png");
    let points: std::cell::RefCell<Vec<(f64, f64)>> = Default::default();
    let mut val_points: Vec<(f64, f64)> = Vec::new();
    let history = ff3d::train::trainer::train(
        &model,
        &train_set,
        &val_set,
        &opts,
        start_epoch,
        optimizer_state.as_ref(),
        out,
        &provenance,
        |epoch, step, steps, loss| {
            bar.inc(1);
            bar.set_message(format!("epoch {}/{epochs} loss {loss:.3}", epoch + 1));
            points.borrow_mut().push((epoch as f64 + step as f64 / steps as f64, loss));
        },
        |r| {
            if !val_set.is_empty() {
                val_points.push((r.epoch as f64, r.val_ap25));
            }
            let line = format!("epoch {:>3}: loss {:.4} (cls {:.3} reg {:.3} ctr {:.3} occ {:.3}), val AP@0.25 {:.3} AP@0.5 {:.3} AR@0.25 {:.3}, {:.0} s",
                r.epoch, r.loss, r.terms.cls, r.terms.reg, r.terms.ctr, r.terms.occ, r.val_ap25, r.val_ap50, r.val_ar25, r.seconds);
            // Without a terminal (a log file) the bar is hidden: the epoch lines still go out.
            if bar.is_hidden() { eprintln!("{line}") } else { bar.println(line) }
            let smooth: Vec<(f64, f64)> = points.borrow().chunks(10).map(|c| (c[c.len() - 1].0, c.iter().map(|p| p.1).sum::<f64>() / c.len() as f64)).collect();
            let mut series = vec![("training loss (mean of 10 steps)", smooth)];
            if !val_points.is_empty() {
                series.push(("validation AP@0.25", val_points.clone()));
            }
            if let Err(e) = ff3d::plot::line_chart(&curve_path, "ff3d training", "epoch", "loss / AP", &series) {
                bar.println(format!("warning: {e}"));
            }
        },
    )
    .map_err(anyhow::Error::msg)?;
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    if json {
        println!("{}", serde_json::json!({ "out": out.display().to_string(), "seconds": seconds, "history": history, "loss_curve": curve_path.display().to_string() }));
    } else {
        println!("wrote {} after {} epochs in {:.0} s; loss curve {}", out.display(), epochs, seconds, curve_path.display());
    }
    Ok(())
}

fn weights_cmd(weights: &Path, png: Option<&Path>, json: bool) -> Result<()> {
    let w = ff3d::model::weights::Weights::load(weights)?;
    // Earlier runs (before each --resume), then the last one: JSON lists of epoch records.
    let mut history: Vec<serde_json::Value> = Vec::new();
    let earlier = w.provenance.get("history_before_resume").map(String::as_str).unwrap_or("");
    for (i, part) in earlier.lines().chain(w.provenance.get("history").map(String::as_str)).enumerate() {
        if part.trim().is_empty() {
            continue;
        }
        let records: Vec<serde_json::Value> = serde_json::from_str(part).with_context(|| format!("{}: training history part {i} is not a JSON list", weights.display()))?;
        history.extend(records);
    }
    let field = |r: &serde_json::Value, k: &str| r.get(k).and_then(serde_json::Value::as_f64).unwrap_or(f64::NAN);
    if let Some(png) = png {
        // A run started with --init-from counts its epochs from 1 again: chart them after the
        // epochs the file already had.
        let mut model_epoch = Vec::with_capacity(history.len());
        let (mut offset, mut last) = (0.0, 0.0);
        for r in &history {
            let e = field(r, "epoch");
            if e <= last {
                offset += last;
            }
            last = e;
            model_epoch.push(offset + e);
        }
        let series = |k: &str| history.iter().zip(&model_epoch).map(|(r, e)| (*e, field(r, k))).filter(|p| p.1.is_finite()).collect::<Vec<_>>();
        ff3d::plot::line_chart(png, &format!("{} training history", weights.display()), "epoch (runs from --init-from continue the count)", "loss / AP", &[("training loss (epoch mean)", series("loss")), ("validation AP@0.25", series("val_ap25")), ("validation AP@0.5", series("val_ap50"))]).map_err(anyhow::Error::msg)?;
    }
    let commands: Vec<&str> = w.provenance.get("command").map(|c| c.split(" && ").collect()).unwrap_or_default();
    if json {
        println!("{}", serde_json::json!({ "weights": weights.display().to_string(), "config": w.config, "provenance": w.provenance.iter().filter(|(k, _)| !k.starts_with("history")).collect::<std::collections::BTreeMap<_, _>>(), "commands": commands, "history": history, "png": png.map(|p| p.display().to_string()) }));
        return Ok(());
    }
    println!("{}: config '{}' ({} tensors)", weights.display(), w.config.name, w.tensors.len());
    for (k, v) in w.provenance.iter().filter(|(k, _)| !k.starts_with("history") && *k != "command") {
        println!("  {k}: {v}");
    }
    for (i, c) in commands.iter().enumerate() {
        println!("  command {}: {c}", i + 1);
    }
    if !history.is_empty() {
        println!("  epoch   loss   val AP@0.25  AP@0.5  AR@0.25   seconds");
        for r in &history {
            println!("  {:>5} {:>7.4} {:>10.3} {:>8.3} {:>8.3} {:>9.0}", field(r, "epoch"), field(r, "loss"), field(r, "val_ap25"), field(r, "val_ap50"), field(r, "val_ar25"), field(r, "seconds"));
        }
    }
    if let Some(p) = png {
        println!("  history chart: {}", p.display());
    }
    Ok(())
}

fn eval_cmd(weights: &Path, data: &Path, png: Option<&Path>, all_params: &Params, json: bool) -> Result<()> {
    use ff3d::model::weights::Weights;
    let w = Weights::load(weights)?;
    let model = ff3d::infer::cpu::CpuModel::from_weights(&w)?;
    let scans = load_set(data, &w.config)?;
    // The data's colouring against the training set's, where both are recorded.
    if let (Some(trained), Some(here)) = (ff3d::params::training_colouring(&w.provenance), ff3d::train::data::dataset_colorize(data).map_err(anyhow::Error::msg)?) {
        if let Some(d) = ff3d::params::colouring_differences(&trained, &here, &data.display().to_string()) {
            eprintln!("warning: {} was trained on clouds coloured with {d}", weights.display());
        }
    }
    // The detect.* parameters, with every candidate down to 0.01 so AP integrates the whole curve.
    let params = ff3d::infer::DetectParams { score_threshold: 0.01, ..all_params.detect.to_detect() };
    let bar = count_bar(scans.len() as u64, "detecting");
    if json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let mut results = Vec::new();
    let mut latencies = Vec::new();
    for s in &scans {
        let t = Instant::now();
        let r = ff3d::train::trainer::evaluate_model(&model, std::slice::from_ref(s), &params)?;
        latencies.push(t.elapsed().as_secs_f64() * 1e3);
        results.extend(r);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let m25 = ff3d::eval::evaluate(&results, 0.25);
    let m50 = ff3d::eval::evaluate(&results, 0.5);
    latencies.sort_by(f64::total_cmp);
    let latency = latencies[latencies.len() / 2];
    let class_name = |c: usize| w.config.classes.get(c).cloned().unwrap_or_else(|| format!("class {c}"));
    let png = match png {
        Some(p) => p.to_path_buf(),
        None => {
            let stem = weights.file_stem().map_or("eval".into(), |s| s.to_string_lossy());
            Path::new("out").join(format!("{stem}.pr.png"))
        }
    };
    // A model that detects nothing has no curve to draw; its figures (all 0) still count.
    let chart = if m25.curve.is_empty() && m50.curve.is_empty() {
        eprintln!("warning: no detection scored 0.01 or more on {}: no precision-recall chart written", data.display());
        None
    } else {
        if let Some(dir) = png.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {} for the precision-recall chart", dir.display()))?;
        }
        ff3d::plot::line_chart(&png, "precision-recall", "recall", "precision", &[("IoU 0.25", m25.curve.clone()), ("IoU 0.5", m50.curve.clone())]).map_err(anyhow::Error::msg)?;
        Some(png.display().to_string())
    };
    if json {
        let per_class = |m: &ff3d::eval::Metrics| m.per_class.iter().map(|c| serde_json::json!({ "class": class_name(c.class), "ap": c.ap, "ar": c.ar, "tp": c.true_positives, "gt": c.ground_truth, "detections": c.detections })).collect::<Vec<_>>();
        let strip = |m: &ff3d::eval::Metrics| serde_json::json!({ "ap": m.ap, "ar": m.ar, "tp": m.true_positives, "gt": m.ground_truth, "centre_error_mm": m.centre_error_mm, "diameter_error_mm": m.diameter_error_mm, "centre_bias_mm": m.centre_bias_mm, "best_f1": { "score_threshold": m.best_f1[0], "precision": m.best_f1[1], "recall": m.best_f1[2], "f1": m.best_f1[3] }, "classes": per_class(m) });
        println!("{}", serde_json::json!({ "weights": weights.display().to_string(), "data": data.display().to_string(), "scans": scans.len(),
            "iou_0.25": strip(&m25), "iou_0.5": strip(&m50), "latency_ms_median": latency, "pr_png": chart }));
    } else {
        let fruits = if w.config.classes.len() == 1 { format!("{}s", w.config.classes[0]) } else { format!("fruits of {} classes", w.config.classes.len()) };
        println!("{} on {} ({} scans, {} {fruits})", weights.display(), data.display(), scans.len(), m25.ground_truth);
        println!("  AP@0.25 {:.3}  AR@0.25 {:.3}   AP@0.5 {:.3}  AR@0.5 {:.3}", m25.ap, m25.ar, m50.ap, m50.ar);
        // With several classes AP is their mean (a detection counts only on its own class).
        if w.config.classes.len() > 1 {
            for (c25, c50) in m25.per_class.iter().zip(&m50.per_class) {
                println!("    {:<12} AP@0.25 {:.3}  AR@0.25 {:.3}   AP@0.5 {:.3}  ({} labelled, {} detections)", class_name(c25.class), c25.ap, c25.ar, c50.ap, c25.ground_truth, c25.detections);
            }
        }
        println!("  matched at IoU 0.25: centre error {:.1} mm, diameter error {:.1} mm", m25.centre_error_mm, m25.diameter_error_mm);
        let b = m25.centre_bias_mm;
        println!("  mean centre offset (detection - truth, frame of the scan) x {:+.1}  y {:+.1}  z {:+.1} mm", b[0], b[1], b[2]);
        let f = m25.best_f1;
        println!("  best F1 at IoU 0.25: {:.3} (precision {:.3}, recall {:.3}) with detect.score_threshold {:.3}", f[3], f[1], f[2], f[0]);
        println!("  latency {latency:.0} ms per scan (median, CPU executor); precision-recall chart {}", chart.as_deref().unwrap_or("none (nothing detected)"));
    }
    Ok(())
}

fn bench_detect(executor: &str, config: &str, weights: Option<&Path>, iterations: u32, json: bool) -> Result<()> {
    use ff3d::sim::scenario::{Session, SimConfig};
    if !["cpu", "gpu"].contains(&executor) {
        bail!("--executor '{executor}': expected cpu or gpu");
    }
    if iterations == 0 {
        bail!("--iterations must be at least 1");
    }
    let w = match weights {
        Some(p) => ff3d::model::weights::Weights::load(p)?,
        None => {
            let c = ff3d::model::ModelConfig::by_name(config).with_context(|| format!("--config '{config}': expected compact or paper"))?;
            ff3d::infer::cpu::CpuModel::new(&c, 0).map_err(anyhow::Error::msg)?.to_weights(Default::default())?
        }
    };
    let model = ff3d::infer::cpu::CpuModel::from_weights(&w)?;
    let session = Session::new(&SimConfig::default(), 0).map_err(anyhow::Error::msg)?;
    let pose = session.scan_path(1)[0];
    let joints = session.reach(&pose, &ff3d::nbv::ur5::HOME).context("bench view unreachable")?;
    let view = session.simulate_view(0, joints).map_err(anyhow::Error::msg)?;
    let mut xyz: Vec<[f32; 3]> = view.lidar.points.iter().map(|p| { let q = session.t_camera_lidar_true * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64); [q.x as f32, q.y as f32, q.z as f32] }).collect();
    xyz.truncate(100_000);
    let rgb = vec![[0.4f32, 0.5, 0.3]; xyz.len()];
    // One pass over the scan: the network's latency. detect.grid_shifts N costs N passes.
    let params = ff3d::infer::DetectParams { grid_shifts: 1, ..Default::default() };
    let voxels = ff3d::sparse::voxelize(&xyz, &rgb, model.graph.config.voxel_size);
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let time = |f: &dyn Fn() -> Result<()>| -> Result<f64> {
        let mut v = Vec::new();
        for _ in 0..iterations {
            let t = Instant::now();
            f()?;
            v.push(t.elapsed().as_secs_f64() * 1e3);
        }
        Ok(median(v))
    };
    let vox_ms = time(&|| {
        std::hint::black_box(ff3d::sparse::voxelize(&xyz, &rgb, model.graph.config.voxel_size));
        Ok(())
    })?;
    let cpu_ms = time(&|| {
        std::hint::black_box(model.detect(&xyz, &rgb, &params)?);
        Ok(())
    })?;
    // The GPU executor on the same scan, in the same run: CPU is its baseline.
    let gpu = if executor == "gpu" {
        let ctx = std::sync::Arc::new(ff3d::infer::gpu::GpuContext::new()?);
        let g = ff3d::infer::gpu::GpuModel::from_weights(ctx.clone(), &w)?;
        g.detect(&xyz, &rgb, &params)?; // warm-up: pipelines, first allocations
        let ms = time(&|| {
            std::hint::black_box(g.detect(&xyz, &rgb, &params)?);
            Ok(())
        })?;
        // Where one scan's time goes (a further run, after the timed ones).
        let (_, stages) = g.detect_timed(&xyz, &rgb, &params)?;
        Some((ctx.describe(), ms, stages))
    } else {
        None
    };
    if json {
        println!("{}", serde_json::json!({ "bench": "detect", "executor": executor, "config": model.graph.config.name, "points": xyz.len(),
            "voxels": voxels.coords.len(), "cpu_ms_per_scan_median": cpu_ms, "gpu_ms_per_scan_median": gpu.as_ref().map(|g| g.1), "adapter": gpu.as_ref().map(|g| g.0.clone()),
            "gpu_to_cpu_ratio": gpu.as_ref().map(|g| g.1 / cpu_ms), "gpu_stages": gpu.as_ref().map(|g| g.2.clone()), "voxelize_ms": vox_ms, "threads": rayon::current_num_threads(), "passes": 1 }));
    } else {
        println!("detect ({}): {} points, {} voxels, median of {iterations}, one pass (detect.grid_shifts N takes N)", model.graph.config.name, xyz.len(), voxels.coords.len());
        println!("  cpu executor:  {cpu_ms:8.1} ms per scan ({} threads)", rayon::current_num_threads());
        if let Some((name, ms, s)) = &gpu {
            println!("  gpu executor:  {ms:8.1} ms per scan on {name}   gpu/cpu ratio {:.2}", ms / cpu_ms);
            println!("    one scan: voxelize {:.1} ms, kernel maps (CPU) {:.1} ms, uploads and recording {:.1} ms, waiting on the GPU {:.1} ms, top-k + NMS (CPU) {:.2} ms", s.voxelize_ms, s.kernel_maps_ms, s.encode_ms, s.gpu_wait_ms, s.nms_ms);
            println!("    {} dispatches ({} split to fit the binding size), {} union-adds fused into a conv, {:.1} MB uploaded, {:.1} kB read back", s.dispatches, s.split_dispatches, s.fused_unions, s.upload_bytes as f64 / 1e6, s.readback_bytes as f64 / 1e3);
            println!("    largest binding: {:.2} MB read whole, {:.2} MB a chunk", s.max_whole_binding as f64 / 1e6, s.max_chunk_binding as f64 / 1e6);
        }
        println!("  voxelization alone: {vox_ms:.1} ms");
    }
    Ok(())
}
