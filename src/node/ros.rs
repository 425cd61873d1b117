//! The ros2-client wiring: `ff3d node` (subscribe → sync → latest-wins queue → worker →
//! publish), `ff3d play` (a bag's topics over DDS with their recorded timing) and `ff3d echo`
//! (print a topic as JSON lines). DDS runs only here; the pipeline is `core`.

use std::collections::{HashMap, VecDeque};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _, Result};
use ros2_client::dds::rustdds::Topic;
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, QosProfile};
use serde::{de::DeserializeOwned, Serialize};

use crate::msgs::{self, RosMessage};
use crate::params::Params;

use super::convert::{diagnostics_msg, output_messages};
use super::parameters::{ParameterServices, SettableParams};
use super::core::{Input, InputStage, Perception, ScanInput, ScanOutput, StageTimes};

/// What the standard ROS 2 command-line arguments asked for.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RosArgs {
    pub params_files: Vec<PathBuf>,
    /// `name:=value` parameter overrides.
    pub overrides: Vec<String>,
    /// `-r from:=to` topic remappings (after `__node` and `__ns` are taken out).
    pub remaps: Vec<(String, String)>,
    pub node_name: Option<String>,
    pub namespace: Option<String>,
    /// `--log-level [logger:=]LEVEL`, in order (a later one for the same logger wins).
    pub log_levels: Vec<(Option<String>, LogLevel)>,
    /// `--disable-rosout-logs`, `--disable-stdout-logs` (rcl's; the last of each pair given wins).
    pub disable_rosout_logs: bool,
    pub disable_stdout_logs: bool,
}

/// Where and from which level the node logs, as rcl's arguments set it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Logging {
    pub level: LogLevel,
    /// On `/rosout`.
    pub rosout: bool,
    /// On the console (stderr, as rcutils writes it).
    pub console: bool,
}

impl RosArgs {
    /// The node's logging: [`RosArgs::log_level`] for its logger, and the outputs not disabled.
    pub fn logging(&self, logger: &str) -> Logging {
        Logging { level: self.log_level(logger), rosout: !self.disable_rosout_logs, console: !self.disable_stdout_logs }
    }

    /// The level for the node's logger `logger` (`[namespace.]name`, as rcl names it): the
    /// last `--log-level` naming it, else the last without a name, else info.
    pub fn log_level(&self, logger: &str) -> LogLevel {
        let named = self.log_levels.iter().rev().find(|(n, _)| n.as_deref() == Some(logger));
        let default = self.log_levels.iter().rev().find(|(n, _)| n.is_none());
        named.or(default).map_or(LogLevel::default(), |(_, l)| *l)
    }
}

/// A ROS 2 logger severity (rcutils'), least severe first; messages below the level are not
/// printed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord)]
pub enum LogLevel {
    Debug,
    #[default]
    Info,
    Warn,
    Error,
    Fatal,
}

impl std::str::FromStr for LogLevel {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<LogLevel> {
        Ok(match s.to_ascii_lowercase().as_str() {
            "debug" => LogLevel::Debug,
            // `unset` defers to the default level, which for this node's logger is info.
            "info" | "unset" => LogLevel::Info,
            "warn" => LogLevel::Warn,
            "error" => LogLevel::Error,
            "fatal" => LogLevel::Fatal,
            _ => bail!("--log-level {s}: expected debug, info, warn, error, fatal or unset (optionally logger_name:=LEVEL)"),
        })
    }
}

/// The node's logger name as rcl makes it: the namespace's segments and the name, joined by
/// dots (`/left` + `picker` → `left.picker`).
pub fn logger_name(params: &Params) -> String {
    params.node.namespace.split('/').filter(|s| !s.is_empty()).chain([params.node.name.as_str()]).collect::<Vec<_>>().join(".")
}

/// The node's log lines, filtered by the level: on stderr in rcutils' console format and, once
/// the node exists, on `/rosout` as rcl sends them (the logger's name, the system clock's stamp
/// even with use_sim_time, the source file and line), so rqt_console, Foxglove's log panel and
/// `ros2 topic echo /rosout` show them.
#[derive(Clone)]
struct Log {
    logger: String,
    level: LogLevel,
    console: bool,
    rosout: Option<Arc<ros2_client::Publisher<msgs::Log>>>,
}

impl Log {
    #[track_caller]
    fn info(&self, message: &str) {
        self.write(LogLevel::Info, message, std::panic::Location::caller());
    }

    #[track_caller]
    fn warn(&self, message: &str) {
        self.write(LogLevel::Warn, message, std::panic::Location::caller());
    }

    #[track_caller]
    fn error(&self, message: &str) {
        self.write(LogLevel::Error, message, std::panic::Location::caller());
    }

    fn write(&self, level: LogLevel, message: &str, at: &std::panic::Location) {
        if level < self.level {
            return;
        }
        let (label, code) = match level {
            LogLevel::Debug => ("DEBUG", msgs::Log::DEBUG),
            LogLevel::Info => ("INFO", msgs::Log::INFO),
            LogLevel::Warn => ("WARN", msgs::Log::WARN),
            LogLevel::Error => ("ERROR", msgs::Log::ERROR),
            LogLevel::Fatal => ("FATAL", msgs::Log::FATAL),
        };
        if self.console {
            eprintln!("[{label}] [{}]: {message}", self.logger);
        }
        if let Some(rosout) = &self.rosout {
            let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
            let line = msgs::Log { stamp: msgs::Time::from_nanos(stamp), level: code, name: self.logger.clone(), msg: message.to_string(), file: at.file().to_string(), function: String::new(), line: at.line() };
            // Not sent when a reader has not acknowledged a full send window (one that cannot
            // be reached): logging must never hold up the node.
            let _ = rosout.publish(line);
        }
    }
}

/// `/rosout`: rcl's QoS for it (reliable, transient local, keep last 1000, a 10 s lifespan), so
/// a console that starts after the node still gets its recent lines; a write that finds the send
/// window full fails at once instead of waiting.
fn rosout_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Fail)
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1000 })
        .lifespan(Some(Duration::from_secs(10)))
}

/// Parses `--ros-args … [--]` as rcl does: `-p/--param name:=value`, `-r/--remap from:=to`
/// (`__node:=`, `__ns:=` included), `--params-file FILE`, `--log-level L`. Arguments before
/// `--ros-args` or after `--` are errors (ff3d takes none).
pub fn parse_ros_args(args: &[String]) -> Result<RosArgs> {
    let mut out = RosArgs::default();
    let mut in_ros = false;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = |flag: &str| it.next().cloned().with_context(|| format!("{flag} needs a value"));
        match a.as_str() {
            "--ros-args" => in_ros = true,
            "--" => in_ros = false,
            "-p" | "--param" if in_ros => {
                let v = value(a)?;
                if !v.contains(":=") {
                    bail!("{a} {v}: expected name:=value");
                }
                out.overrides.push(v);
            }
            "-r" | "--remap" if in_ros => {
                let v = value(a)?;
                let (from, to) = v.split_once(":=").with_context(|| format!("{a} {v}: expected from:=to"))?;
                match from {
                    "__node" | "__name" => out.node_name = Some(to.to_string()),
                    "__ns" => out.namespace = Some(to.to_string()),
                    _ => out.remaps.push((from.to_string(), to.to_string())),
                }
            }
            "--params-file" if in_ros => out.params_files.push(PathBuf::from(value(a)?)),
            "--log-level" if in_ros => {
                let v = value(a)?;
                out.log_levels.push(match v.split_once(":=") {
                    Some((logger, level)) if !logger.is_empty() => (Some(logger.to_string()), level.parse()?),
                    Some(_) => bail!("--log-level {v}: expected LEVEL or logger_name:=LEVEL"),
                    None => (None, v.parse()?),
                });
            }
            "--enclave" if in_ros => {
                value(a)?;
            }
            "--enable-rosout-logs" if in_ros => out.disable_rosout_logs = false,
            "--disable-rosout-logs" if in_ros => out.disable_rosout_logs = true,
            "--enable-stdout-logs" if in_ros => out.disable_stdout_logs = false,
            "--disable-stdout-logs" if in_ros => out.disable_stdout_logs = true,
            // rcl's log file (spdlog); ff3d writes none.
            "--enable-external-lib-logs" | "--disable-external-lib-logs" if in_ros => {}
            other => bail!("unexpected argument '{other}' (ROS arguments go after --ros-args)"),
        }
    }
    Ok(out)
}

/// `ROS_DOMAIN_ID` (0 when unset); anything but 0..=232 is an error.
pub fn domain_id() -> Result<u16> {
    match std::env::var("ROS_DOMAIN_ID") {
        Err(_) => Ok(0),
        Ok(s) if s.trim().is_empty() => Ok(0),
        Ok(s) => match s.trim().parse::<u16>() {
            Ok(d) if d <= 232 => Ok(d),
            _ => bail!("ROS_DOMAIN_ID='{s}': expected an integer 0..232"),
        },
    }
}

fn context() -> Result<Context> {
    let d = domain_id()?;
    Context::with_options(ContextOptions::new().domain_id(d)).map_err(|e| anyhow::anyhow!("DDS participant on domain {d}: {e:?}"))
}

/// Sensor-data QoS: best effort (or reliable), keep last `depth`, volatile.
fn sensor_qos(params: &Params) -> QosProfile {
    let q = QosProfile::subscription_default().history(History::KeepLast { depth: params.node.sensor_qos_depth as usize });
    if params.node.sensor_qos_reliable { q.reliability_reliable(WhenFull::DEFAULT) } else { q.reliability_best_effort() }
}

fn reliable_qos(depth: usize) -> QosProfile {
    QosProfile::publisher_default().history(History::KeepLast { depth })
}

/// `/tf_static`: reliable, transient local, as tf2's static broadcaster.
fn tf_static_qos() -> QosProfile {
    QosProfile::publisher_default().durability(Durability::TransientLocal).history(History::KeepLast { depth: 100 })
}

fn topic_of<T: RosMessage>(node: &Node, name: &str, qos: &QosProfile) -> Result<Topic> {
    let n = Name::parse(name).map_err(|e| anyhow::anyhow!("topic name '{name}': {e:?}"))?;
    node.create_topic(&n, MessageTypeName::new(T::PACKAGE, T::NAME), qos).map_err(|e| anyhow::anyhow!("topic {name}: {e:?}"))
}

fn publisher<T: RosMessage + Serialize>(node: &mut Node, name: &str, qos: QosProfile) -> Result<ros2_client::Publisher<T>> {
    let t = topic_of::<T>(node, name, &qos)?;
    node.create_publisher::<T>(&t, Some(qos)).map_err(|e| anyhow::anyhow!("publisher {name}: {e:?}"))
}

fn subscription<T: RosMessage + DeserializeOwned + 'static>(node: &mut Node, name: &str, qos: QosProfile) -> Result<ros2_client::Subscription<T>> {
    let t = topic_of::<T>(node, name, &qos)?;
    node.create_subscription::<T>(&t, Some(qos)).map_err(|e| anyhow::anyhow!("subscription {name}: {e:?}"))
}

/// A bounded queue where a push into a full queue drops the oldest entry (latest wins).
pub struct LatestQueue<T> {
    items: Mutex<VecDeque<T>>,
    ready: Condvar,
    capacity: usize,
    pub dropped: AtomicU64,
    pub max_depth: AtomicU64,
}

impl<T> LatestQueue<T> {
    pub fn new(capacity: usize) -> Self {
        LatestQueue { items: Mutex::new(VecDeque::new()), ready: Condvar::new(), capacity: capacity.max(1), dropped: AtomicU64::new(0), max_depth: AtomicU64::new(0) }
    }

    pub fn push(&self, item: T) {
        let mut q = self.items.lock().expect("queue lock");
        if q.len() >= self.capacity {
            q.pop_front();
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
        q.push_back(item);
        self.max_depth.fetch_max(q.len() as u64, Ordering::Relaxed);
        self.ready.notify_one();
    }

    /// The oldest entry, waiting up to `timeout`.
    pub fn pop(&self, timeout: Duration) -> Option<T> {
        let q = self.items.lock().expect("queue lock");
        let (mut q, _) = self.ready.wait_timeout_while(q, timeout, |q| q.is_empty()).expect("queue lock");
        q.pop_front()
    }

    pub fn len(&self) -> usize {
        self.items.lock().expect("queue lock").len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// std_srvs/srv/Trigger's request: empty, so rosidl gives it its placeholder byte.
#[derive(Debug, Clone, Default, Serialize, serde::Deserialize)]
pub struct TriggerRequest {
    pub structure_needs_at_least_one_member: u8,
}
impl ros2_client::Message for TriggerRequest {}

/// std_srvs/srv/Trigger's response.
#[derive(Debug, Clone, Default, Serialize, serde::Deserialize)]
pub struct TriggerResponse {
    pub success: bool,
    pub message: String,
}
impl ros2_client::Message for TriggerResponse {}

/// Logs a warning at most once per interval per key, with the count suppressed meanwhile.
struct RateLog {
    log: Log,
    interval: Duration,
    last: HashMap<String, (Instant, u64)>,
}

impl RateLog {
    #[track_caller]
    fn warn(&mut self, key: &str, message: &str) {
        let now = Instant::now();
        let e = self.last.entry(key.to_string()).or_insert((now - self.interval - Duration::from_millis(1), 0));
        if now.duration_since(e.0) >= self.interval {
            let suppressed = if e.1 > 0 { format!(" ({} more since the last report)", e.1) } else { String::new() };
            self.log.warn(&format!("{message}{suppressed}"));
            *e = (now, 0);
        } else {
            e.1 += 1;
        }
    }
}

/// The lifetime counts that make the node's `/diagnostics` WARN (the values carry them all).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WarnCounts {
    pub malformed: u64,
    pub parameter_requests_failed: u64,
    pub scans_failed: u64,
    pub detections_non_finite: u64,
    pub points_outside_detector_grid: u64,
}

impl WarnCounts {
    /// The status for what went wrong since the `before` report: WARN, naming it, when any of
    /// these grew, else OK. Judged by the period, not the node's whole life, so one scan
    /// skipped at start-up (no CameraInfo yet, say) does not leave the node WARN for good, as
    /// replay judges each scan by itself; the lifetime totals stay in the values.
    pub fn status_since(&self, before: &WarnCounts) -> (u8, String) {
        let grew = |now: u64, then: u64, what: &str| (now > then).then(|| format!("{} {what}", now - then));
        let problems: Vec<String> = [
            grew(self.malformed, before.malformed, "input message(s) rejected"),
            grew(self.parameter_requests_failed, before.parameter_requests_failed, "parameter request(s) failed"),
            grew(self.scans_failed, before.scans_failed, "scan(s) failed"),
            grew(self.detections_non_finite, before.detections_non_finite, "detection(s) with a non-finite centre, size or score"),
            grew(self.points_outside_detector_grid, before.points_outside_detector_grid, "point(s) beyond the detector grid's reach"),
        ]
        .into_iter()
        .flatten()
        .collect();
        if problems.is_empty() {
            (msgs::DiagnosticStatus::OK, "running".into())
        } else {
            (msgs::DiagnosticStatus::WARN, format!("running; since the last report: {} (totals in the values)", problems.join(", ")))
        }
    }
}

/// Resident memory of this process (kB), from /proc: status's VmRSS is in kB whatever the
/// kernel's page size (statm counts pages, 16 or 64 KiB on some aarch64 kernels).
pub fn resident_kb() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Runs the node's spinner (discovery, graph, /clock; ros2-client's parameter services
/// for `play` and `echo`, the node serves its own) on a thread of
/// its own until `stop`.
fn spawn_spinner(node: &mut Node, stop: Arc<AtomicBool>) -> Result<std::thread::JoinHandle<()>> {
    let spinner = node.spinner().map_err(|e| anyhow::anyhow!("spinner: {e:?}"))?;
    Ok(std::thread::spawn(move || {
        let ex = smol::LocalExecutor::new();
        let _task = ex.spawn(async move {
            let _ = spinner.spin().await;
        });
        smol::block_on(ex.run(async {
            while !stop.load(Ordering::Relaxed) {
                smol::Timer::after(Duration::from_millis(50)).await;
            }
        }));
    }))
}

/// Figures the diagnostics report.
#[derive(Debug, Default, Clone, serde::Serialize)]
struct Figures {
    scans_processed: u64,
    /// Map resets done (`~/reset_map`).
    map_resets: u64,
    /// Detections made: one a scan, or one a window of `detect.accumulate_scans` scans.
    detector_runs: u64,
    scans_failed: u64,
    /// Clouds thinned to detect.max_points.
    thinned: u64,
    /// Lidar points with a NaN or infinite coordinate; detector input beyond its grid.
    non_finite_points: u64,
    outside_detector_grid: u64,
    /// Detector input farther than detect.max_range_m from the camera.
    beyond_detector_range: u64,
    /// Detections not mapped, their centre outside map.crop_box_m.
    outside_crop_box: u64,
    /// Lidar returns that grew no obstacle, beyond obstacles.max_range_m.
    beyond_obstacle_range: u64,
    /// Detections not mapped, a non-finite centre, size or score.
    non_finite_detections: u64,
    /// Scans in the open window, not yet detected (`detect.accumulate_scans`).
    awaiting_detection: usize,
    /// The map's reported fruits, candidates and obstacle Gaussians after the last scan or reset.
    map_size: (usize, usize, usize),
    last: StageTimes,
    max_total_ms: f64,
}

/// How long the node stays up after publishing its last window's outputs at shutdown: the
/// reliable writers' send and first repair round on a local network.
const SHUTDOWN_LINGER: Duration = Duration::from_millis(500);

/// Runs the node until SIGINT/SIGTERM (or `stop`); `logging`: its logger's level and outputs
/// (see [`RosArgs::logging`]).
pub fn run_node(params: Params, remaps: &[(String, String)], logging: Logging, stop: Arc<AtomicBool>) -> Result<()> {
    let mut console = Log { logger: logger_name(&params), level: logging.level, console: logging.console, rosout: None };
    let mut perception = Perception::new(&params)?;
    let mut inputs = InputStage::new(&params)?;
    let remap = |t: String| remaps.iter().find(|(from, _)| *from == t || params.resolve_topic(from) == t).map(|(_, to)| params.resolve_topic(to)).unwrap_or(t);
    let topic = |t: &str| remap(params.resolve_topic(t));

    let ctx = context()?;
    // `ros2 param set`: a parameter the pipeline applies while running is checked with the
    // others (the set is refused, with the reason, if the whole is invalid) and handed to the
    // worker, which takes it before its next scan; the rest are read at start, so a change is
    // refused rather than silently not applied.
    let settable = Arc::new(SettableParams::new(params.clone()));
    let options = super::parameters::node_options(&params, &settable);
    let ns = params.node.namespace.clone();
    let mut node = ctx.new_node(NodeName::new(&ns, &params.node.name).map_err(|e| anyhow::anyhow!("node name '{}' in namespace '{ns}': {e:?}", params.node.name))?, options).map_err(|e| anyhow::anyhow!("creating the node: {e:?}"))?;
    if logging.rosout {
        console.rosout = Some(Arc::new(publisher::<msgs::Log>(&mut node, "/rosout", rosout_qos())?));
    }
    let rmw = std::env::var("RMW_IMPLEMENTATION").ok().filter(|r| !r.trim().is_empty());
    let mapping = super::parameters::service_mapping(rmw.as_deref());
    let parameter_services = ParameterServices::new(&mut node, &params, settable.clone(), mapping)?;
    // `~/reset_map` (std_srvs/Trigger): forget the fruit map and obstacles before the next scan
    // (a new tree, the platform moved on), without restarting the node.
    let reset_map = {
        let fqn = node.fully_qualified_name();
        let name = Name::new(&fqn, "reset_map").map_err(|e| anyhow::anyhow!("service name {fqn}/reset_map: {e:?}"))?;
        let qos = QosProfile::publisher_default().history(History::KeepLast { depth: 10 });
        node.create_server::<TriggerRequest, TriggerResponse>(mapping, &name, &ros2_client::ServiceTypeName::new("std_srvs", "Trigger"), qos.clone(), qos).map_err(|e| anyhow::anyhow!("{fqn}/reset_map: {e:?}"))?
    };
    let reset_requested = Arc::new(AtomicBool::new(false));
    if params.use_sim_time {
        // ros2-client's store keeps use_sim_time itself; its set switches the node's clock.
        node.set_parameter(crate::params::USE_SIM_TIME, ros2_client::ParameterValue::Boolean(true)).map_err(|e| anyhow::anyhow!("use_sim_time: {e}"))?;
    }

    let t = &params.topics;
    let sensor = sensor_qos(&params);
    // The input topics as subscribed: resolved, then remapped; image_transport's base topic
    // resolved and remapped, then its transport's suffix (which a remap of the whole name may
    // move too). The failure counters and log lines name these.
    let input_topics = crate::params::InputTopics {
        lidar: topic(&t.lidar),
        image: match t.image_transport.as_str() {
            "compressed" => remap(format!("{}/compressed", topic(&t.image))),
            _ => topic(&t.image),
        },
        camera_info: topic(&t.camera_info),
        camera_pose: topic(&t.camera_pose),
        tf_static: topic(&t.tf_static),
    };
    inputs.topics = input_topics.clone();
    perception.topics = input_topics.clone();
    let sub_cloud = subscription::<msgs::PointCloud2>(&mut node, &input_topics.lidar, sensor.clone())?;
    let sub_image = (t.image_transport == "raw").then(|| subscription::<msgs::Image>(&mut node, &input_topics.image, sensor.clone())).transpose()?;
    let sub_compressed = (t.image_transport == "compressed").then(|| subscription::<msgs::CompressedImage>(&mut node, &input_topics.image, sensor.clone())).transpose()?;
    let sub_info = subscription::<msgs::CameraInfo>(&mut node, &input_topics.camera_info, sensor.clone())?;
    let sub_pose = subscription::<msgs::PoseStamped>(&mut node, &input_topics.camera_pose, sensor.clone())?;
    let sub_tf = subscription::<msgs::TFMessage>(&mut node, &input_topics.tf_static, tf_static_qos())?;
    let out_qos = reliable_qos(10);
    let pub_det = publisher::<msgs::Detection3DArray>(&mut node, &topic(&t.detections), out_qos.clone())?;
    let pub_fruits = publisher::<msgs::FruitArray>(&mut node, &topic(&t.fruits), out_qos.clone())?;
    let pub_markers = publisher::<msgs::MarkerArray>(&mut node, &topic(&t.markers), out_qos.clone())?;
    // Latched: sent at most once a period, so a display that joins late gets the current set at once.
    let latched = QosProfile::publisher_default().durability(Durability::TransientLocal).history(History::KeepLast { depth: 1 });
    let pub_obstacle_markers = publisher::<msgs::MarkerArray>(&mut node, &topic(&t.obstacle_markers), latched)?;
    let pub_goal = publisher::<msgs::PoseStamped>(&mut node, &topic(&t.nbv_goal), out_qos.clone())?;
    let pub_nbv = publisher::<msgs::NextBestView>(&mut node, &topic(&t.nbv), out_qos.clone())?;
    let pub_cloud = publisher::<msgs::PointCloud2>(&mut node, &topic(&t.colored_points), reliable_qos(2))?;
    let pub_diag = publisher::<msgs::DiagnosticArray>(&mut node, &topic(&t.diagnostics), reliable_qos(10))?;
    console.info(&format!(
        "node {} on DDS domain {} (ros2-client, {:?}; RMW_IMPLEMENTATION {}: parameter services in {}); detector {}; {}; subscribed to {}, {}, {}, {}, {}",
        node.fully_qualified_name(),
        ctx.domain_id(),
        ros2_client::COMPILED_ROS_DISTRO,
        rmw.as_deref().unwrap_or("unset"),
        if mapping == ros2_client::ServiceMapping::Cyclone { "rmw_cyclonedds_cpp's mapping" } else { "the enhanced mapping (rmw_fastrtps_cpp's)" },
        params.detect.weights,
        perception.executor_line,
        input_topics.lidar,
        input_topics.image,
        input_topics.camera_info,
        input_topics.camera_pose,
        input_topics.tf_static
    ));
    if let Some(r) = rmw.as_deref().filter(|r| r.contains("zenoh")) {
        console.warn(&format!("RMW_IMPLEMENTATION={r}: ff3d speaks DDS only (ros2-client); nodes on Zenoh do not see its topics or services"));
    }
    if let Some(w) = &perception.colouring_warning {
        console.warn(&format!("{}: {w}", params.detect.weights));
    }

    // The spinner (discovery, /clock) on its own executor thread; the parameter
    // services are answered by the reader loop below.
    // The spinner outlives the worker: at shutdown the node stays whole while its last
    // window's outputs go out.
    let spin_stop = Arc::new(AtomicBool::new(false));
    let spin_thread = spawn_spinner(&mut node, spin_stop.clone())?;

    let queue: Arc<LatestQueue<ScanInput>> = Arc::new(LatestQueue::new(params.node.queue_depth as usize));
    let figures = Arc::new(Mutex::new(Figures::default()));
    let failures = Arc::new(Mutex::new(std::collections::BTreeMap::<String, u64>::new()));
    let log = Arc::new(Mutex::new(RateLog { log: console.clone(), interval: Duration::from_secs_f64(params.node.log_interval_s), last: HashMap::new() }));

    // Worker: the slow part, behind the queue, so DDS reading never waits for the detector.
    // At shutdown it detects the open window (`detect.accumulate_scans`), as `ff3d replay`
    // does at a bag's end, and returns what it left: (the window's scans, whether their
    // detection went through, scans still queued).
    let worker = {
        let (queue, figures, failures, log, stop, settable, console, reset_requested) = (queue.clone(), figures.clone(), failures.clone(), log.clone(), stop.clone(), settable.clone(), console.clone(), reset_requested.clone());
        std::thread::spawn(move || {
            // A scan, or the window of scans a scan closed, that could not be processed.
            let failed = |e: &str, line: String| {
                // Logged per reason as counted (bounded: one per reason, not per value in it).
                let key = super::core::count_reason(&mut failures.lock().expect("failures lock"), e.to_string(), 1);
                log.lock().expect("log lock").warn(&key, &line);
                figures.lock().expect("figures lock").scans_failed += 1;
            };
            let publish_obstacles = |perception: &Perception, stamp: msgs::Time| {
                if let Err(e) = pub_obstacle_markers.publish(super::convert::obstacle_markers_msg(perception, stamp)) {
                    log.lock().expect("log lock").warn("publish", &format!("publishing obstacle_markers: {e:?}"));
                }
            };
            let handle = |result: Result<ScanOutput, String>, perception: &Perception| match result {
                Ok(out) => {
                    if let Some(e) = &out.detection_error {
                        failed(e, format!("scans not detected: {e}"));
                    }
                    let m = output_messages(perception, &out);
                    let mut errs = Vec::new();
                    if let Some(d) = m.detections {
                        errs.push(pub_det.publish(d).err().map(|e| format!("detections: {e:?}")));
                    }
                    if let Some(c) = m.colored {
                        errs.push(pub_cloud.publish(c).err().map(|e| format!("colored_points: {e:?}")));
                    }
                    if let Some(f) = m.fruits {
                        errs.push(pub_fruits.publish(f).err().map(|e| format!("fruits: {e:?}")));
                    }
                    if let Some(mk) = m.markers {
                        errs.push(pub_markers.publish(mk).err().map(|e| format!("markers: {e:?}")));
                    }
                    if let Some(mk) = m.obstacle_markers {
                        errs.push(pub_obstacle_markers.publish(mk).err().map(|e| format!("obstacle_markers: {e:?}")));
                    }
                    if let (Some(g), Some(n)) = (m.nbv_goal, m.nbv) {
                        errs.push(pub_goal.publish(g).err().map(|e| format!("nbv_goal: {e:?}")));
                        errs.push(pub_nbv.publish(n).err().map(|e| format!("nbv: {e:?}")));
                    }
                    for e in errs.into_iter().flatten() {
                        log.lock().expect("log lock").warn("publish", &format!("publishing {e}"));
                    }
                    let mut f = figures.lock().expect("figures lock");
                    f.scans_processed += u64::from(out.has_scan);
                    f.detector_runs += u64::from(out.detected_scans > 0);
                    f.thinned += u64::from(out.thinned_from.is_some());
                    f.non_finite_points += out.non_finite_points as u64;
                    f.outside_detector_grid += out.outside_detector_grid as u64;
                    f.beyond_detector_range += out.beyond_detector_range as u64;
                    f.outside_crop_box += out.outside_crop_box as u64;
                    f.beyond_obstacle_range += out.beyond_obstacle_range as u64;
                    f.non_finite_detections += out.non_finite_detections as u64;
                    f.awaiting_detection = perception.scans_awaiting_detection();
                    f.map_size = perception.map_size();
                    f.last = out.times;
                    f.max_total_ms = f.max_total_ms.max(out.times.total);
                }
                Err(e) => failed(&e, format!("scan skipped: {e}")),
            };
            // Parameters set since the last scan apply to the next (taken after the wait, so a
            // set that came during it is not one scan late).
            let take_params = |perception: &mut Perception| {
                if reset_requested.swap(false, Ordering::Relaxed) {
                    let (fruits, gaussians) = perception.reset_map();
                    let mut f = figures.lock().expect("figures lock");
                    f.map_resets += 1;
                    f.map_size = perception.map_size();
                    drop(f);
                    console.info(&format!("map reset (~/reset_map): {fruits} fruit entries and {gaussians} obstacle Gaussians forgotten"));
                }
                let Some((next, names)) = settable.take_changes() else { return };
                let entries = next.entries();
                let value = |n: &String| entries.iter().find(|e| &e.name == n).map_or_else(String::new, |e| serde_json::to_string(&e.value).unwrap_or_default());
                let set: Vec<String> = names.iter().map(|n| format!("{n} = {}", value(n))).collect();
                let had_warning = perception.colouring_warning.is_some();
                match perception.set_params(&next) {
                    Ok(applied) => {
                        console.info(&format!("parameters set, applied from the next scan: {}", set.join(", ")));
                        let gone = &applied.fruits_outside_crop_box;
                        if !gone.is_empty() {
                            console.info(&format!("map.crop_box_m: {} map fruit(s) outside the new box removed (ids {gone:?})", gone.len()));
                        }
                        if let (false, Some(w)) = (had_warning, &perception.colouring_warning) {
                            console.warn(&format!("{}: {w}", next.detect.weights));
                        }
                    }
                    // Checked as a whole when set; kept for a change that slipped past.
                    Err(e) => console.warn(&format!("parameters not applied ({}): {e}", set.join(", "))),
                }
            };
            while !stop.load(Ordering::Relaxed) {
                let scan = queue.pop(Duration::from_millis(100));
                take_params(&mut perception);
                let Some(scan) = scan else {
                    if let Some(result) = super::core::guarded("the open window's detection", || perception.flush_if_idle()) {
                        handle(result, &perception);
                    }
                    // The scans stopped: the obstacle markers held back by their period go now.
                    if let Some(stamp) = perception.idle_obstacle_markers() {
                        publish_obstacles(&perception, stamp);
                    }
                    continue;
                };
                let result = super::core::guarded("the scan", || Some(perception.process(&scan))).expect("a result");
                let failed = result.is_err();
                handle(result, &perception);
                // A failed scan leaves the open window as it was: a stream of them (an image
                // encoding the node cannot read) keeps the queue busy and would hold that
                // window's detections for good, so its idle timeout is checked here too.
                if failed {
                    if let Some(result) = super::core::guarded("the open window's detection", || perception.flush_if_idle()) {
                        handle(result, &perception);
                    }
                }
                // A lost GPU fails every later scan: leave, so a launch respawn opens it again.
                if let Some(why) = perception.detector.device_lost() {
                    console.error(&format!("the GPU device is lost ({why}); exiting so a launch respawn can restart the node"));
                    return (0, true, queue.len());
                }
            }
            take_params(&mut perception);
            let window = perception.scans_awaiting_detection();
            let detected = match perception.flush() {
                Some(result) => {
                    let ok = result.is_ok();
                    handle(result, &perception);
                    ok
                }
                None => true,
            };
            if let Some(stamp) = perception.pending_obstacle_markers() {
                publish_obstacles(&perception, stamp);
            }
            (window, detected, queue.len())
        })
    };

    // Reader loop: take every message, sync, hand complete scans to the worker.
    let diag_period = Duration::from_secs_f64(params.node.diagnostics_period_s);
    let mut next_diag = Instant::now() + diag_period;
    let mut warned_before = WarnCounts::default();
    let mut rejected_seen = 0u64;
    let mut extrinsic_fallbacks_seen = 0u64;
    let mut frame_mismatches_seen = 0u64;
    let mut parameter_requests_failed = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let mut got = false;
        let mut take = |input: Option<Result<Input, String>>, name: &str, inputs: &mut InputStage| match input {
            Some(Ok(i)) => {
                got = true;
                for scan in inputs.push(i) {
                    queue.push(scan);
                }
            }
            Some(Err(e)) => {
                got = true;
                inputs.counters.reject(name, format!("undecodable message: {e}"));
            }
            None => {}
        };
        take(sub_cloud.take().map_err(|e| format!("{e:?}")).transpose().map(|r| r.map(|(m, _)| Input::Cloud(m))), &input_topics.lidar, &mut inputs);
        if let Some(sub) = &sub_image {
            take(sub.take().map_err(|e| format!("{e:?}")).transpose().map(|r| r.map(|(m, _)| Input::Image(m))), &input_topics.image, &mut inputs);
        }
        if let Some(sub) = &sub_compressed {
            take(sub.take().map_err(|e| format!("{e:?}")).transpose().map(|r| r.map(|(m, _)| Input::CompressedImage(m))), &input_topics.image, &mut inputs);
        }
        take(sub_info.take().map_err(|e| format!("{e:?}")).transpose().map(|r| r.map(|(m, _)| Input::CameraInfo(m))), &input_topics.camera_info, &mut inputs);
        take(sub_pose.take().map_err(|e| format!("{e:?}")).transpose().map(|r| r.map(|(m, _)| Input::Pose(m))), &input_topics.camera_pose, &mut inputs);
        take(sub_tf.take().map_err(|e| format!("{e:?}")).transpose().map(|r| r.map(|(m, _)| Input::TfStatic(m))), &input_topics.tf_static, &mut inputs);
        loop {
            match reset_map.receive_request() {
                Ok(Some((id, _))) => {
                    got = true;
                    reset_requested.store(true, Ordering::Relaxed);
                    let answer = TriggerResponse { success: true, message: "the fruit map and the obstacle Gaussians are cleared before the next scan".into() };
                    if let Err(e) = reset_map.send_response(id, answer) {
                        parameter_requests_failed += 1;
                        log.lock().expect("log lock").warn("reset_map", &format!("reset_map: answering: {e:?}"));
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    parameter_requests_failed += 1;
                    log.lock().expect("log lock").warn("reset_map", &format!("reset_map: unreadable request: {e:?}"));
                    break;
                }
            }
        }
        let (answered, errors) = parameter_services.serve(&node);
        got |= answered > 0 || !errors.is_empty();
        parameter_requests_failed += errors.len() as u64;
        for e in errors {
            log.lock().expect("log lock").warn("parameter services", &format!("parameter request failed ({parameter_requests_failed} so far): {e}"));
        }
        let malformed = inputs.counters.malformed();
        if malformed > rejected_seen {
            let reason = &inputs.counters.last_rejected;
            log.lock().expect("log lock").warn("input", &format!("input rejected ({malformed} so far), the last: {reason}"));
            rejected_seen = malformed;
        }
        if inputs.counters.extrinsic_from_params > extrinsic_fallbacks_seen {
            extrinsic_fallbacks_seen = inputs.counters.extrinsic_from_params;
            let why = inputs.counters.extrinsic_from_params_reason.as_deref().unwrap_or("");
            log.lock().expect("log lock").warn("extrinsic", &format!("{extrinsic_fallbacks_seen} cloud(s) coloured with the extrinsic.* parameters: no camera-Lidar transform on {}: {why}", input_topics.tf_static));
        }
        if inputs.counters.camera_frame_mismatch > frame_mismatches_seen {
            frame_mismatches_seen = inputs.counters.camera_frame_mismatch;
            let frames = inputs.counters.camera_frame_mismatch_frames.as_deref().unwrap_or("");
            log.lock().expect("log lock").warn("camera frame", &format!("{frame_mismatches_seen} scan(s) with the image in another frame than CameraInfo ({frames}): the image's frame is used"));
        }
        if Instant::now() >= next_diag {
            next_diag += diag_period;
            let f = figures.lock().expect("figures lock").clone();
            let sync = inputs.sync_stats();
            let failed: u64 = failures.lock().expect("failures lock").values().sum();
            let values: Vec<(String, String)> = vec![
                ("scans_processed".into(), f.scans_processed.to_string()),
                ("detector_runs".into(), f.detector_runs.to_string()),
                ("scans_failed".into(), failed.to_string()),
                ("queue_depth".into(), queue.len().to_string()),
                ("queue_max_depth".into(), queue.max_depth.load(Ordering::Relaxed).to_string()),
                ("dropped_queue_full".into(), queue.dropped.load(Ordering::Relaxed).to_string()),
                ("dropped_sync".into(), (sync.no_image + sync.no_pose + sync.queue_full).to_string()),
                ("matched_without_pose".into(), sync.matched_without_pose.to_string()),
                ("late".into(), sync.late.to_string()),
                ("time_resets".into(), inputs.counters.time_resets.to_string()),
                ("map_resets".into(), f.map_resets.to_string()),
                ("clouds_with_parameter_extrinsic".into(), inputs.counters.extrinsic_from_params.to_string()),
                ("camera_frame_mismatch".into(), inputs.counters.camera_frame_mismatch.to_string()),
                ("malformed".into(), malformed.to_string()),
                ("messages".into(), inputs.counters.messages.to_string()),
                ("parameter_requests_failed".into(), parameter_requests_failed.to_string()),
                ("thinned_clouds".into(), f.thinned.to_string()),
                ("points_non_finite".into(), f.non_finite_points.to_string()),
                ("points_outside_detector_grid".into(), f.outside_detector_grid.to_string()),
                ("points_beyond_detector_range".into(), f.beyond_detector_range.to_string()),
                ("detections_outside_crop_box".into(), f.outside_crop_box.to_string()),
                ("points_beyond_obstacle_range".into(), f.beyond_obstacle_range.to_string()),
                ("detections_non_finite".into(), f.non_finite_detections.to_string()),
                ("scans_awaiting_detection".into(), f.awaiting_detection.to_string()),
                ("map_fruits".into(), f.map_size.0.to_string()),
                ("map_candidates".into(), f.map_size.1.to_string()),
                ("obstacle_gaussians".into(), f.map_size.2.to_string()),
                ("latency_ms.decode".into(), format!("{:.2}", f.last.decode)),
                ("latency_ms.colorize".into(), format!("{:.2}", f.last.colorize)),
                ("latency_ms.detect".into(), format!("{:.2}", f.last.detect)),
                ("latency_ms.fill".into(), format!("{:.2}", f.last.fill)),
                ("latency_ms.refine".into(), format!("{:.2}", f.last.refine)),
                ("latency_ms.map".into(), format!("{:.2}", f.last.map)),
                ("latency_ms.obstacles".into(), format!("{:.2}", f.last.obstacles)),
                ("latency_ms.nbv".into(), format!("{:.2}", f.last.nbv)),
                ("latency_ms.total".into(), format!("{:.2}", f.last.total)),
                ("latency_ms.total_max".into(), format!("{:.2}", f.max_total_ms)),
                ("resident_kb".into(), resident_kb().map_or("unknown".into(), |k| k.to_string())),
            ];
            let counts = WarnCounts { malformed, parameter_requests_failed, scans_failed: failed, detections_non_finite: f.non_finite_detections, points_outside_detector_grid: f.outside_detector_grid };
            let (level, message) = counts.status_since(&warned_before);
            warned_before = counts;
            // The node's clock: /clock's time with use_sim_time (0 until the first), else the system's.
            let now = msgs::Time::from_nanos(node.time_now().to_nanos().max(0) as u64);
            let _ = pub_diag.publish(diagnostics_msg(now, &params.node.name, level, &message, &values));
        }
        if !got {
            std::thread::sleep(Duration::from_millis(1));
        }
        if worker.is_finished() && !stop.load(Ordering::Relaxed) {
            // Outside a scan (publishing, a lock): the node would run on with no pipeline.
            console.error("the pipeline's worker stopped (see above: a panic, or the GPU device lost); exiting so a launch respawn can restart the node");
            stop.store(true, Ordering::Relaxed);
            spin_stop.store(true, Ordering::Relaxed);
            spin_thread.join().ok();
            // So /rosout's readers get why, before the participant goes.
            std::thread::sleep(SHUTDOWN_LINGER);
            bail!("the pipeline's worker thread stopped");
        }
    }
    let (window, detected, queued) = worker.join().unwrap_or((0, true, 0));
    if window > 0 {
        // Reliable readers get the last window's outputs before the participant goes.
        std::thread::sleep(SHUTDOWN_LINGER);
    }
    spin_stop.store(true, Ordering::Relaxed);
    spin_thread.join().ok();
    let f = figures.lock().expect("figures lock").clone();
    let failed: u64 = failures.lock().expect("failures lock").values().sum();
    let window = if detected { format!("{window} scans of the open window detected") } else { format!("the detection of the open window's {window} scans failed (above)") };
    console.info(&format!(
        "stopped after {} scans ({} detector runs, {failed} scans failed); at shutdown {window}, {queued} queued scans and {} clouds waiting for their image or pose not processed",
        f.scans_processed,
        f.detector_runs,
        inputs.pending()
    ));
    if console.rosout.is_some() {
        // So /rosout's reliable readers get that line before the participant goes.
        std::thread::sleep(SHUTDOWN_LINGER);
    }
    Ok(())
}

/// A publisher of one bag topic that takes the bag's CDR bytes (decoded into the topic's type
/// first, so a malformed recorded message is reported, not sent).
type RawPublish = Box<dyn Fn(&[u8]) -> Result<(), String>>;

fn raw_publisher(node: &mut Node, topic: &str, type_name: &str) -> Result<Option<RawPublish>> {
    let qos = if topic.ends_with("tf_static") { tf_static_qos() } else { reliable_qos(5) };
    let type_name = msgs::canonical_type_name(type_name);
    macro_rules! try_type {
        ($t:ident) => {
            if type_name == <msgs::$t as RosMessage>::type_name() {
                let p = publisher::<msgs::$t>(node, topic, qos)?;
                return Ok(Some(Box::new(move |bytes: &[u8]| {
                    let m: msgs::$t = msgs::decode(bytes).map_err(|e| e.to_string())?;
                    p.publish(m).map_err(|e| format!("{e:?}"))
                })));
            }
        };
    }
    use msgs::*;
    crate::for_each_message_type!(try_type);
    Ok(None)
}

/// What `play` did: messages published, and per topic those it could not publish.
#[derive(Debug, Default)]
pub struct PlayReport {
    pub published: u64,
    /// `topic (type)` → messages of a type ff3d cannot publish.
    pub unknown_type: std::collections::BTreeMap<String, u64>,
    /// `topic: error` → messages that did not decode or that the writer refused.
    pub failed: std::collections::BTreeMap<String, u64>,
    /// Where a damaged bag stopped the reading (each loop replays what came before it).
    pub read_error: Option<String>,
}

/// Publishes a bag's messages with their recorded spacing (scaled by 1/rate).
pub fn play(bag: &std::path::Path, rate: f64, looped: bool, topics: &[String], stop: Arc<AtomicBool>) -> Result<PlayReport> {
    // Below 0.001 the waits between messages overflow a Duration.
    if !(rate >= 1e-3 && rate.is_finite()) {
        bail!("--rate must be a finite number >= 0.001, got {rate:?}");
    }
    let reader = crate::bag::BagReader::open(bag)?;
    // A --topic the bag lacks (a typo, a namespace) would otherwise play nothing of it, silently.
    let channels = if topics.is_empty() { Vec::new() } else { reader.channels() };
    let missing: Vec<&str> = topics.iter().map(String::as_str).filter(|t| !channels.iter().any(|c| c.topic == *t)).collect();
    if !missing.is_empty() {
        let mut have: Vec<&str> = channels.iter().map(|c| c.topic.as_str()).collect();
        have.sort_unstable();
        have.dedup();
        bail!("{}: no topic {} (--topic); its topics: {}", bag.display(), missing.join(", "), have.join(", "));
    }
    let ctx = context()?;
    let mut node = ctx.new_node(NodeName::new("/", "ff3d_play").expect("valid name"), NodeOptions::new()).map_err(|e| anyhow::anyhow!("creating the node: {e:?}"))?;
    let spin_thread = spawn_spinner(&mut node, stop.clone())?;
    let mut pubs: HashMap<String, Option<RawPublish>> = HashMap::new();
    let mut report = PlayReport::default();
    // Discovery takes a moment; publishing into it would lose the first messages.
    std::thread::sleep(Duration::from_millis(1500));
    'outer: while !stop.load(Ordering::Relaxed) {
        let start = Instant::now();
        let mut first_log: Option<u64> = None;
        let mut read = 0u64;
        let filter: Vec<&str> = topics.iter().map(String::as_str).collect();
        for item in reader.messages(&filter)? {
            read += 1;
            let msg = match item {
                Ok(m) => m,
                Err(e) => {
                    if report.read_error.is_none() {
                        eprintln!("[WARN] [ff3d_play]: {e}; the rest of the bag is skipped");
                    }
                    report.read_error = Some(e.to_string());
                    break;
                }
            };
            if stop.load(Ordering::Relaxed) {
                break 'outer;
            }
            let t0 = *first_log.get_or_insert(msg.log_time_ns);
            let due = Duration::from_secs_f64(msg.log_time_ns.saturating_sub(t0) as f64 * 1e-9 / rate);
            // In short sleeps, so Ctrl-C ends a long gap (a message logged at time 0 before the
            // rest, a broken log time) at once, with the report.
            while let Some(wait) = due.checked_sub(start.elapsed()).filter(|w| !w.is_zero()) {
                if stop.load(Ordering::Relaxed) {
                    break 'outer;
                }
                std::thread::sleep(wait.min(Duration::from_millis(100)));
            }
            let ch = &msg.channel;
            if !pubs.contains_key(&ch.topic) {
                let p = raw_publisher(&mut node, &ch.topic, &ch.type_name)?;
                if p.is_none() {
                    eprintln!("[WARN] [ff3d_play]: {} ({}): unknown type, not published", ch.topic, ch.type_name);
                }
                pubs.insert(ch.topic.clone(), p);
                // Give the new writer a moment to be matched before its first sample.
                std::thread::sleep(Duration::from_millis(300));
            }
            match pubs.get(&ch.topic) {
                Some(Some(p)) => match p(&msg.data) {
                    Ok(()) => report.published += 1,
                    Err(e) => {
                        let key = format!("{}: {e}", ch.topic);
                        let n = report.failed.entry(key.clone()).or_default();
                        // Once per distinct failure: a bag of bad messages would flood the console.
                        if *n == 0 {
                            eprintln!("[WARN] [ff3d_play]: {key} (further ones counted)");
                        }
                        *n += 1;
                    }
                },
                _ => *report.unknown_type.entry(format!("{} ({})", ch.topic, ch.type_name)).or_default() += 1,
            }
        }
        if !looped {
            break;
        }
        if read <= u64::from(report.read_error.is_some()) {
            // Nothing readable to loop over (an empty bag, one damaged before its first
            // message): looping would spin at full speed.
            eprintln!("[WARN] [ff3d_play]: {}: no message to play; not looping", bag.display());
            break;
        }
    }
    // Let reliable writers deliver the last samples before the participant goes.
    std::thread::sleep(Duration::from_millis(1000));
    stop.store(true, Ordering::Relaxed);
    spin_thread.join().ok();
    Ok(report)
}

/// What `echo` saw: messages printed, and those that did not decode (the first one's error).
#[derive(Debug, Default)]
pub struct EchoReport {
    pub printed: u64,
    pub undecodable: u64,
    pub first_error: Option<String>,
}

/// Subscribes to `topic` (`type_name` like `vision_msgs/msg/Detection3DArray`) and prints each
/// message as one JSON line until `count` messages or `timeout`; `transient_local` (reliable):
/// also the messages the publisher keeps for late readers.
pub fn echo(topic: &str, type_name: &str, count: u64, timeout: Duration, reliable: bool, transient_local: bool) -> Result<EchoReport> {
    let ctx = context()?;
    let mut node = ctx.new_node(NodeName::new("/", &format!("ff3d_echo_{}", std::process::id())).expect("valid name"), NodeOptions::new()).map_err(|e| anyhow::anyhow!("creating the node: {e:?}"))?;
    let qos = match (reliable, transient_local) {
        (_, true) => reliable_qos(1000).durability(Durability::TransientLocal),
        (true, false) => reliable_qos(50),
        (false, false) => QosProfile::subscription_default().history(History::KeepLast { depth: 50 }),
    };
    let type_name = msgs::canonical_type_name(type_name);
    type Take = Box<dyn Fn() -> Option<Result<serde_json::Value, String>>>;
    let mut taker: Option<Take> = None;
    macro_rules! try_type {
        ($t:ident) => {
            if taker.is_none() && type_name == <msgs::$t as RosMessage>::type_name() {
                let s = subscription::<msgs::$t>(&mut node, topic, qos.clone())?;
                taker = Some(Box::new(move || match s.take() {
                    Ok(Some((m, _))) => Some(serde_json::to_value(&m).map_err(|e| e.to_string())),
                    Ok(None) => None,
                    Err(e) => Some(Err(format!("{e:?}"))),
                }));
            }
        };
    }
    use msgs::*;
    crate::for_each_message_type!(try_type);
    let taker = taker.with_context(|| format!("unknown message type '{type_name}'"))?;
    let started = Instant::now();
    let mut report = EchoReport::default();
    while report.printed < count && started.elapsed() < timeout {
        match taker() {
            Some(Ok(v)) => {
                println!("{v}");
                report.printed += 1;
            }
            Some(Err(e)) => {
                // Once: a publisher of another layout would flood the console.
                if report.undecodable == 0 {
                    eprintln!("[WARN] [ff3d_echo]: a message on {topic} does not decode as {type_name}: {e} (further ones counted)");
                }
                report.undecodable += 1;
                report.first_error.get_or_insert(e);
            }
            None => std::thread::sleep(std::time::Duration::from_millis(2)),
        }
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_panic_in_the_pipeline_is_that_scans_failure_and_a_result_passes_through() {
        let failed = super::super::core::guarded::<u32>("the scan", || panic!("device lost: {}", 7));
        assert_eq!(failed, Some(Err("the scan panicked: device lost: 7".to_string())));
        assert_eq!(super::super::core::guarded("the scan", || Some(Ok::<u32, String>(3))), Some(Ok(3)));
        assert_eq!(super::super::core::guarded::<u32>("the open window's detection", || None), None);
    }
}
