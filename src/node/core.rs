//! The perception pipeline as plain stages, shared by `ff3d node` (DDS) and `ff3d replay`
//! (bags): [`InputStage`] turns messages into synchronized scans (cheap; runs where messages
//! arrive), [`Perception`] turns a scan into outputs (colorize → detect → map → obstacles →
//! NBV; runs on the worker). Malformed input is counted by topic and reason, never fatal.

use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;
use std::time::Instant;

use crate::geometry::{pose_to_iso, Iso, StaticTfTree};
use crate::infer::refine::{return_colours, RefineParams, RefineStats, ReturnColour};
use crate::infer::{DetectParams, Detection, Detector};
use crate::mapping::world::{ScanReturns, World};
use crate::mapping::{to_base, BaseDetection};
use crate::msgs::{CameraInfo, CompressedImage, Image, PointCloud2, PoseStamped, TFMessage};
use crate::nbv::planner::{plan, NbvParams, NbvResult, Robot};
use crate::nbv::ur5::{self, JointLimits};
use crate::params::{InputTopics, Params};
use crate::sensor::camera::CameraModel;
use crate::sensor::colorize::{transform_points, ColorizeError, ColorizeParams, ColorizeStats, Colorizer, ScanWindow};
use crate::sensor::image::{CameraFrame, ImageError};
use crate::sensor::pointcloud::{read_points, CloudError, CloudStats};
use crate::sensor::sync::{ApproxSync, DropReason, SyncEvent, SyncStats};

/// One input message, decoded.
#[derive(Debug, Clone)]
pub enum Input {
    Cloud(PointCloud2),
    Image(Image),
    /// image_transport's `compressed` (`topics.image_transport`).
    CompressedImage(CompressedImage),
    CameraInfo(CameraInfo),
    Pose(PoseStamped),
    TfStatic(TFMessage),
}

/// A synchronized scan with what is needed to process it.
#[derive(Debug, Clone)]
pub struct ScanInput {
    pub cloud: Arc<PointCloud2>,
    pub image: Arc<CameraFrame>,
    /// T_base_camera, when a pose matched.
    pub pose: Option<Iso>,
    pub camera: CameraModel,
    /// The camera optical frame: the image's `header.frame_id` (CameraInfo's when the image
    /// names none, as image_geometry's `tfFrame` takes it; `frames.camera` when neither does).
    pub camera_frame: String,
    /// T_camera_lidar.
    pub extrinsic: Iso,
    pub extrinsic_from_params: bool,
    /// When the cloud arrived (latency is measured from here).
    pub received: Instant,
}

/// A scan's cloud read and coloured from its image: what every consumer of scans (the
/// node, `colorize`, `bench node`) starts from.
#[derive(Debug, Clone)]
pub struct ColouredScan {
    /// Every finite return, Lidar frame.
    pub lidar: Vec<[f32; 3]>,
    /// The returns the camera saw, coloured, camera frame (`hidden_xyz`: those in the image
    /// that a nearer surface hid).
    pub colored: crate::sensor::colorize::ColoredPoints,
    pub cloud_stats: CloudStats,
    pub colorize_stats: ColorizeStats,
    /// Decoding the image and reading the cloud, ms.
    pub decode_ms: f64,
    /// Colouring, ms.
    pub colorize_ms: f64,
}

/// Why a scan could not be coloured; [`ScanError::topic`] names the input at fault.
#[derive(Debug, thiserror::Error)]
pub enum ScanError {
    #[error(transparent)]
    Image(#[from] ImageError),
    #[error(transparent)]
    Cloud(#[from] CloudError),
    /// The image does not match its CameraInfo, or the colouring parameters are invalid.
    #[error(transparent)]
    Colorize(#[from] ColorizeError),
}

impl ScanError {
    /// The input topic at fault: the cloud's for a cloud that cannot be read, the image's
    /// otherwise (a colouring parameter that is invalid cannot reach here: `Params::validate`
    /// refuses it).
    pub fn topic<'a>(&self, topics: &'a InputTopics) -> &'a str {
        match self {
            ScanError::Cloud(_) => &topics.lidar,
            ScanError::Image(_) | ScanError::Colorize(_) => &topics.image,
        }
    }
}

impl ScanInput {
    /// Decodes the image, reads the cloud and colours it with `colorizer` (whose buffers are
    /// reused between scans).
    pub fn colour(&self, colorizer: &mut Colorizer, params: &ColorizeParams) -> Result<ColouredScan, ScanError> {
        let t = Instant::now();
        let image = self.image.decode((self.camera.width, self.camera.height))?;
        let (points, cloud_stats) = read_points(&self.cloud)?;
        let decode_ms = ms(t);
        let t = Instant::now();
        let (colored, colorize_stats) = colorizer.run(&points.xyz, &self.extrinsic, &self.camera, &image, params)?;
        Ok(ColouredScan { lidar: points.xyz, colored, cloud_stats, colorize_stats, decode_ms, colorize_ms: ms(t) })
    }
}

/// Distinct reasons a reason → count map keeps. An error text can carry values (a
/// quaternion's norm, a byte count, a log time), so a stream of bad messages would otherwise
/// grow the map, and a long-running node's memory, for ever.
pub const MAX_REASONS: usize = 32;

/// Adds `n` to `counts[reason]`; past [`MAX_REASONS`] distinct reasons, a new one is counted
/// under one "further reasons" entry of its source (the text before the first `": "`, a topic),
/// and past a few of those under a single one. Returns the key counted.
pub fn count_reason(counts: &mut BTreeMap<String, u64>, reason: String, n: u64) -> String {
    let key = if counts.len() < MAX_REASONS || counts.contains_key(&reason) {
        reason
    } else {
        let source = reason.split_once(": ").map_or("input", |(source, _)| source);
        let per_source = format!("{source}: further reasons (beyond the first {MAX_REASONS} distinct ones)");
        if counts.contains_key(&per_source) || counts.len() < MAX_REASONS + 8 {
            per_source
        } else {
            format!("further reasons (beyond the first {MAX_REASONS} distinct ones)")
        }
    };
    *counts.entry(key.clone()).or_default() += n;
    key
}

/// Counters of everything that did not become a processed scan.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct InputCounters {
    pub messages: u64,
    /// "topic: reason" → count.
    pub rejected: BTreeMap<String, u64>,
    /// The synchronizer's counters (filled by `InputStage::counters_now`).
    pub sync: SyncStats,
    /// Clouds whose stamp jumped back by more than a second (a bag restarted, the clock was
    /// reset): the synchronizer started over.
    pub time_resets: u64,
    /// Clouds given the parameter extrinsic because /tf_static had no transform (yet) with
    /// `extrinsic.source: tf_static`.
    pub extrinsic_from_params: u64,
    /// Why the last of them had no transform (the lookup's error: the frames it could not
    /// connect and the frames /tf_static has).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub extrinsic_from_params_reason: Option<String>,
    /// Scans whose image names another frame than CameraInfo does (a driver stamps both
    /// alike: a remap or driver setting is wrong). The image's frame is used.
    pub camera_frame_mismatch: u64,
    /// The last mismatch's two frames.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub camera_frame_mismatch_frames: Option<String>,
    /// The newest rejection's full text, for the node's log line.
    #[serde(skip)]
    pub last_rejected: String,
}

impl InputCounters {
    pub fn reject(&mut self, topic: &str, reason: impl std::fmt::Display) {
        let reason = format!("{topic}: {reason}");
        count_reason(&mut self.rejected, reason.clone(), 1);
        self.last_rejected = reason;
    }

    pub fn malformed(&self) -> u64 {
        self.rejected.values().sum()
    }
}

type Cloud = (Instant, Arc<PointCloud2>);

pub struct InputStage {
    params: Params,
    tf: StaticTfTree,
    camera: Option<CameraModel>,
    /// CameraInfo's `header.frame_id`.
    camera_info_frame: String,
    sync: ApproxSync<Cloud, Arc<CameraFrame>, Iso>,
    fallback_extrinsic: Iso,
    last_cloud_ns: Option<u64>,
    /// The topics read and named in the counters: [`Params::input_topics`], or the node's
    /// remapped ones.
    pub topics: InputTopics,
    pub counters: InputCounters,
}

impl InputStage {
    pub fn new(params: &Params) -> Result<Self, crate::params::ParamError> {
        params.validate()?;
        let fallback_extrinsic = params.extrinsic_iso().map_err(|e| crate::params::ParamError::Invalid { key: "extrinsic.rotation".into(), reason: e.to_string() })?;
        Ok(InputStage {
            params: params.clone(),
            tf: StaticTfTree::default(),
            camera: None,
            camera_info_frame: String::new(),
            sync: ApproxSync::new(params.sync.slop_s, params.sync.require_pose, params.sync.max_pending as usize),
            fallback_extrinsic,
            last_cloud_ns: None,
            topics: params.input_topics(),
            counters: InputCounters::default(),
        })
    }

    /// The camera frame CameraInfo names, or `frames.camera` before one has come or when it
    /// names none (replay's /tf from the camera poses ends in it).
    pub fn camera_frame(&self) -> &str {
        if self.camera_info_frame.is_empty() { &self.params.frames.camera } else { &self.camera_info_frame }
    }

    /// Clouds waiting for their image or pose.
    pub fn pending(&self) -> usize {
        self.sync.pending()
    }

    fn reject_unstamped(&mut self, topic: &str) -> Vec<SyncEvent<Cloud, Arc<CameraFrame>, Iso>> {
        self.counters.reject(topic, UNSTAMPED);
        Vec::new()
    }

    /// Feeds one message; returns the scans it completed.
    pub fn push(&mut self, input: Input) -> Vec<ScanInput> {
        self.counters.messages += 1;
        let topics = &self.topics;
        let events = match input {
            Input::TfStatic(m) => {
                for e in self.tf.add_message(&m) {
                    self.counters.reject(&topics.tf_static, e);
                }
                Vec::new()
            }
            Input::CameraInfo(info) => {
                // Rectified images go with P and no distortion, raw ones with K and D.
                let model = if self.params.topics.image_rectified { CameraModel::from_camera_info_rectified(&info) } else { CameraModel::from_camera_info(&info) };
                match model {
                    Ok(c) => {
                        self.camera = Some(c);
                        self.camera_info_frame = crate::geometry::frame_name(&info.header.frame_id).to_string();
                    }
                    Err(e) => self.counters.reject(&topics.camera_info, e),
                }
                Vec::new()
            }
            // Stamped 0: no time at all (a driver before its clock syncs, sim time before
            // /clock). Matched by stamp it would meet nothing, and a cloud would look like
            // time going back, restarting the synchronizer and dropping what waits.
            Input::Image(img) if img.header.stamp.to_nanos() == 0 => self.reject_unstamped(&self.topics.image.clone()),
            Input::CompressedImage(img) if img.header.stamp.to_nanos() == 0 => self.reject_unstamped(&self.topics.image.clone()),
            Input::Pose(p) if p.header.stamp.to_nanos() == 0 => self.reject_unstamped(&self.topics.camera_pose.clone()),
            Input::Cloud(c) if c.header.stamp.to_nanos() == 0 => self.reject_unstamped(&self.topics.lidar.clone()),
            Input::Image(img) => self.sync.push_image(img.header.stamp.to_nanos(), Arc::new(CameraFrame::Raw(img))),
            Input::CompressedImage(img) => self.sync.push_image(img.header.stamp.to_nanos(), Arc::new(CameraFrame::Compressed(img))),
            Input::Pose(p) => {
                // The map lives in `frames.base`: a pose in another frame (odom, world) would
                // put it there under the wrong name.
                let frame = crate::geometry::frame_name(&p.header.frame_id);
                if !frame.is_empty() && frame != crate::geometry::frame_name(&self.params.frames.base) {
                    self.counters.reject(&topics.camera_pose, format!("pose is in frame '{frame}', not frames.base '{}' (set frames.base to the pose's frame, or publish the pose in it)", self.params.frames.base));
                    Vec::new()
                } else {
                    match pose_to_iso(&p.pose) {
                        Ok(iso) => self.sync.push_pose(p.header.stamp.to_nanos(), iso),
                        Err(e) => {
                            self.counters.reject(&topics.camera_pose, e);
                            Vec::new()
                        }
                    }
                }
            }
            Input::Cloud(c) => {
                let t = c.header.stamp.to_nanos();
                // Time went back (a bag restarted, sim time reset): what waits is matched with
                // what came before, then matching starts over with the images and poses of the
                // new time line (stamped more than a second before the last cloud).
                let mut events = Vec::new();
                if let Some(last) = self.last_cloud_ns.filter(|last| t + 1_000_000_000 < *last) {
                    self.counters.time_resets += 1;
                    events = self.sync.restart(t.saturating_sub(self.sync.slop_ns())..last - 1_000_000_000);
                }
                self.last_cloud_ns = Some(t);
                events.extend(self.sync.push_cloud(t, (Instant::now(), Arc::new(c))));
                events
            }
        };
        self.to_scans(events)
    }

    /// Feeds one bag message: those on the input topics are decoded and pushed (one that does
    /// not decode is counted under its topic), the rest ignored. Returns the scans completed.
    pub fn push_bag_message(&mut self, msg: &crate::bag::BagMessage) -> Vec<ScanInput> {
        let topics = &self.topics;
        let topic = msg.channel.topic.as_str();
        let input = if topic == topics.lidar {
            msg.decode::<PointCloud2>().map(Input::Cloud)
        } else if topic == topics.image {
            match self.params.topics.image_transport.as_str() {
                "compressed" => msg.decode::<CompressedImage>().map(Input::CompressedImage),
                _ => msg.decode::<Image>().map(Input::Image),
            }
        } else if topic == topics.camera_info {
            msg.decode::<CameraInfo>().map(Input::CameraInfo)
        } else if topic == topics.camera_pose {
            msg.decode::<PoseStamped>().map(Input::Pose)
        } else if topic == topics.tf_static {
            msg.decode::<TFMessage>().map(Input::TfStatic)
        } else {
            return Vec::new();
        };
        match input {
            Ok(input) => self.push(input),
            Err(e) => {
                self.counters.reject(topic, e);
                Vec::new()
            }
        }
    }

    /// Matches what is still pending (end of a bag); matching starts over after it.
    pub fn flush(&mut self) -> Vec<ScanInput> {
        let events = self.sync.restart(0..0);
        self.to_scans(events)
    }

    /// The synchronizer's counters.
    pub fn sync_stats(&self) -> SyncStats {
        self.sync.stats
    }

    /// All counters, the synchronizer's included.
    pub fn counters_now(&self) -> InputCounters {
        InputCounters { sync: self.sync.stats, ..self.counters.clone() }
    }

    fn to_scans(&mut self, events: Vec<SyncEvent<Cloud, Arc<CameraFrame>, Iso>>) -> Vec<ScanInput> {
        let mut out = Vec::new();
        for e in events {
            let m = match e {
                SyncEvent::Matched(m) => m,
                SyncEvent::Dropped { reason: DropReason::Late, .. } => continue, // counted by the sync
                SyncEvent::Dropped { .. } => continue,
            };
            let (received, cloud) = m.cloud.value;
            let Some(camera) = self.camera.clone() else {
                self.counters.reject(&self.topics.lidar, "no CameraInfo received yet");
                continue;
            };
            let lidar_frame = if cloud.header.frame_id.is_empty() { self.params.frames.lidar.clone() } else { cloud.header.frame_id.clone() };
            let image_frame = crate::geometry::frame_name(&m.image.value.header().frame_id);
            let camera_frame = if image_frame.is_empty() { self.camera_frame() } else { image_frame }.to_string();
            if !image_frame.is_empty() && !self.camera_info_frame.is_empty() && image_frame != self.camera_info_frame {
                self.counters.camera_frame_mismatch += 1;
                self.counters.camera_frame_mismatch_frames = Some(format!("image in '{image_frame}', CameraInfo in '{}'", self.camera_info_frame));
            }
            let (extrinsic, from_params) = match self.params.extrinsic.source.as_str() {
                "tf_static" => match self.tf.lookup(&camera_frame, &lidar_frame) {
                    Ok(t) => (t, false),
                    // The launch race (the drivers before robot_state_publisher): colouring by
                    // an extrinsic nobody set would put this scan's fruits and obstacles in
                    // the map at the wrong place for good. Skip it, counted, as a tf2 message
                    // filter would, until /tf_static connects the frames.
                    Err(_) if self.fallback_extrinsic == Iso::identity() => {
                        self.counters.reject(&self.topics.lidar, EXTRINSIC_NOT_YET);
                        continue;
                    }
                    Err(e) => {
                        self.counters.extrinsic_from_params += 1;
                        self.counters.extrinsic_from_params_reason = Some(e.to_string());
                        (self.fallback_extrinsic, true)
                    }
                },
                _ => (self.fallback_extrinsic, true),
            };
            out.push(ScanInput { cloud, image: m.image.value, pose: m.pose.map(|p| p.value), camera, camera_frame, extrinsic, extrinsic_from_params: from_params, received });
        }
        out
    }
}

/// Why a cloud, image or pose stamped 0 is skipped.
pub const UNSTAMPED: &str = "header.stamp is 0 (no time: the driver's clock not set yet, or sim time before /clock): skipped, as it matches nothing by time";

/// What a parameter change did to the state kept across scans.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ParamsApplied {
    /// Map fruits removed because a new `map.crop_box_m` leaves them out (their ids).
    pub fruits_outside_crop_box: Vec<u32>,
}

/// Why a scan is skipped with `extrinsic.source: tf_static` before /tf_static connects its
/// frames and the `extrinsic.*` fallback is still the identity default.
pub const EXTRINSIC_NOT_YET: &str = "no camera-Lidar transform on /tf_static (yet) and extrinsic.* left at the identity: scan skipped (set extrinsic.* to the calibration to colour with it, or extrinsic.source:=param to use the identity)";

/// When a bag has no message on the camera image topic of `topics.image_transport` but has
/// the other transport's: what to set (a bag recorded with the compressed images only, say).
pub fn image_transport_hint(channels: &[crate::bag::ChannelInfo], params: &Params) -> Option<String> {
    let has = |topic: &str| channels.iter().any(|c| c.topic == topic);
    let expected = params.image_topic();
    if has(&expected) {
        return None;
    }
    let mut other = params.clone();
    other.topics.image_transport = if params.topics.image_transport == "compressed" { "raw" } else { "compressed" }.into();
    let found = other.image_topic();
    has(&found).then(|| format!("the bag has no {expected} but has {found}: set topics.image_transport to '{0}' (-p topics.image_transport:={0})", other.topics.image_transport))
}

/// When a bag made no scan: each input a scan needs that the bag has no message channel for,
/// with the bag's topics of that type (a topic renamed on the robot, a namespace not set). The
/// image is left to [`image_transport_hint`] when that applies.
pub fn missing_inputs(channels: &[crate::bag::ChannelInfo], topics: &InputTopics, params: &Params) -> Vec<String> {
    use crate::msgs::{canonical_type_name, RosMessage};
    let image_type = if params.topics.image_transport == "compressed" { CompressedImage::type_name() } else { Image::type_name() };
    let mut needed = vec![("topics.lidar", &topics.lidar, PointCloud2::type_name()), ("topics.camera_info", &topics.camera_info, CameraInfo::type_name())];
    if image_transport_hint(channels, params).is_none() {
        needed.insert(1, ("topics.image", &topics.image, image_type));
    }
    if params.sync.require_pose {
        needed.push(("topics.camera_pose", &topics.camera_pose, PoseStamped::type_name()));
    }
    needed
        .into_iter()
        .filter(|(_, topic, _)| !channels.iter().any(|c| &c.topic == *topic))
        .map(|(param, topic, type_name)| {
            let mut same_type: Vec<&str> = channels.iter().filter(|c| canonical_type_name(&c.type_name) == type_name).map(|c| c.topic.as_str()).collect();
            same_type.sort_unstable();
            same_type.dedup();
            let has = if same_type.is_empty() { format!("it has no {type_name} topic") } else { format!("its {type_name} topics: {}", same_type.join(", ")) };
            format!("the bag has no {topic} ({param}); {has}")
        })
        .collect()
}

/// Milliseconds per stage of one scan.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct StageTimes {
    pub decode: f64,
    pub colorize: f64,
    pub detect: f64,
    /// The uncoloured returns given their neighbours' colour for the fits
    /// (`refine.fill_radius_mrad`; 0 when `refine.enabled` is false).
    pub fill: f64,
    /// Sphere refinement of the detections and of the map fruits (`refine.enabled`).
    pub refine: f64,
    pub map: f64,
    pub obstacles: f64,
    pub nbv: f64,
    /// Cloud received → outputs ready.
    pub total: f64,
}

/// What one scan produced (plain data; `convert` makes the messages).
#[derive(Debug, Clone)]
pub struct ScanOutput {
    /// The scan's stamp (its coloured cloud's).
    pub stamp: crate::msgs::Time,
    /// Per detection, the id of the map fruit (or candidate) it joined; empty without a map
    /// update (no camera pose), `None` for one not mapped.
    pub detection_fruit_ids: Vec<Option<u32>>,
    /// False for the output of [`Perception::flush`]: detections, no scan of its own.
    pub has_scan: bool,
    /// Scans the detections are of: 0 when this scan only joined the open window
    /// (`detect.accumulate_scans`), else the window's (1 when every scan is detected alone).
    pub detected_scans: usize,
    /// The last of those scans' stamp (the detections', fruits' and plan's).
    pub detections_stamp: crate::msgs::Time,
    /// In the camera optical frame `detections_frame` (the detected scans' camera frame).
    pub detections: Vec<Detection>,
    pub detections_frame: String,
    /// Coloured points and their frame (`frames.base` when a pose matched and
    /// `colorize.output_frame` is base, else the camera frame).
    pub colored_xyz: Vec<[f32; 3]>,
    pub colored_rgb: Vec<[u8; 3]>,
    pub colored_frame: String,
    pub colorize_stats: ColorizeStats,
    /// Lidar points with a NaN or infinite coordinate (many drivers send NaN for no return).
    pub non_finite_points: usize,
    /// Detector input points beyond its grid's reach (`ModelConfig::grid_reach_m`), not detected.
    pub outside_detector_grid: usize,
    /// Detector input points farther than `detect.max_range_m` from the camera, not detected.
    pub beyond_detector_range: usize,
    /// The map after this scan, the obstacle Gaussians and the plan (None without a pose).
    pub map_updated: bool,
    /// This map update also publishes the obstacle markers (`markers.*`); only ever set with
    /// `map_updated`.
    pub obstacle_markers_due: bool,
    pub nbv: Option<NbvResult>,
    /// Lidar points in each map fruit in this scan (by fruit id).
    pub fruit_points: HashMap<u32, u32>,
    pub times: StageTimes,
    /// Set when the cloud had more than `detect.max_points` detector input points (coloured,
    /// plus hidden ones for a model that takes them): how many there were.
    pub thinned_from: Option<usize>,
    /// What the sphere refinement did to this scan's detections and to the map fruits they
    /// matched (zero when `refine.enabled` is false).
    pub refine_detections: RefineStats,
    pub refine_map: RefineStats,
    /// Map fruits merged into an older entry of the same fruit after this scan.
    pub merged_fruits: usize,
    /// Detections not mapped: their centre outside `map.crop_box_m`.
    pub outside_crop_box: usize,
    /// Lidar returns that grew no obstacle, beyond `obstacles.max_range_m`.
    pub beyond_obstacle_range: usize,
    /// Detections not mapped: a non-finite centre, size or score, or a diameter not above zero.
    pub non_finite_detections: usize,
    /// Why the detection this scan led to failed (the detector's error: a GPU refusing a
    /// merged cloud too large for it, say), of the window it closed early or of the one it
    /// filled (with `detect.accumulate_scans` 1, of itself): those scans are not detected, the
    /// rest of the output stands (the coloured cloud, the counts), a scan that starts a new
    /// window is kept in it, and the caller counts the failure as a failed scan.
    pub detection_error: Option<String>,
}

impl ScanOutput {
    /// An output with nothing detected, coloured or mapped yet: the stages fill it in.
    fn nothing_yet(stamp: crate::msgs::Time, has_scan: bool, camera_frame: &str) -> Self {
        ScanOutput {
            thinned_from: None,
            stamp,
            has_scan,
            detected_scans: 0,
            detection_error: None,
            detections_stamp: stamp,
            detections: Vec::new(),
            detections_frame: camera_frame.to_string(),
            detection_fruit_ids: Vec::new(),
            colored_xyz: Vec::new(),
            colored_rgb: Vec::new(),
            colored_frame: camera_frame.to_string(),
            colorize_stats: ColorizeStats::default(),
            non_finite_points: 0,
            outside_detector_grid: 0,
            beyond_detector_range: 0,
            map_updated: false,
            obstacle_markers_due: false,
            nbv: None,
            fruit_points: HashMap::new(),
            times: StageTimes::default(),
            refine_detections: RefineStats::default(),
            refine_map: RefineStats::default(),
            merged_fruits: 0,
            outside_crop_box: 0,
            beyond_obstacle_range: 0,
            non_finite_detections: 0,
        }
    }
}

pub struct Perception {
    pub params: Params,
    colorizer: Colorizer,
    colorize: ColorizeParams,
    pub detector: Detector,
    /// Which executor runs the detector and why (logged once at start).
    pub executor_line: String,
    /// Set when the weight file records a training colouring other than `colorize.*`.
    pub colouring_warning: Option<String>,
    /// The weight file's record of its training set (for `colouring_warning`).
    weights_provenance: std::collections::BTreeMap<String, String>,
    detect: DetectParams,
    refine: RefineParams,
    /// The fruit map, the obstacle Gaussians (`world.field`: as of the last scan, for
    /// markers) and what the planner needs of them.
    pub world: World,
    nbv: NbvParams,
    robot: Robot,
    pub scans: u64,
    /// The detector's class names (from the weight file).
    pub classes: Vec<String>,
    /// Scans from one camera pose waiting for their detection (`detect.accumulate_scans`).
    window: Option<OpenWindow>,
    /// The topics a scan's decode and colouring errors are named by (as [`InputStage::topics`]).
    pub topics: InputTopics,
    /// When the obstacle markers go out (`markers.*`).
    obstacle_markers: super::obstacle_markers::ObstacleMarkerThrottle,
}

/// Consecutive scans from one camera pose, detected together.
struct OpenWindow {
    scans: ScanWindow,
    /// T_base_camera, T_camera_lidar and the camera the window's scans share.
    pose: Option<Iso>,
    extrinsic: Iso,
    camera: CameraModel,
    camera_frame: String,
    last_stamp: crate::msgs::Time,
    /// When the last scan joined (the idle time of [`Perception::flush_if_idle`]).
    last_joined: Instant,
}

/// How far the camera may move between scans of one window (m, rad): a pose reading's jitter
/// while the arm stands still, small against the Lidar's range noise.
const WINDOW_MAX_MOVE_M: f64 = 0.002;
const WINDOW_MAX_TURN_RAD: f64 = 0.0035;

fn same_pose(a: &Iso, b: &Iso) -> bool {
    (a.translation.vector - b.translation.vector).norm() <= WINDOW_MAX_MOVE_M && a.rotation.angle_to(&b.rotation) <= WINDOW_MAX_TURN_RAD
}

impl OpenWindow {
    /// Whether `scan` was taken from the window's pose, with its extrinsic and camera (scans
    /// without a pose join only a window without one: the sensor is taken to stand still),
    /// and stamped after the window's last scan by at most `timeout_s` (an earlier stamp, as
    /// after a time reset, starts a new window).
    fn joins(&self, scan: &ScanInput, timeout_s: f64) -> bool {
        let gap = scan.cloud.header.stamp.as_secs_f64() - self.last_stamp.as_secs_f64();
        if !(0.0..=timeout_s).contains(&gap) {
            return false;
        }
        let pose = match (&self.pose, &scan.pose) {
            (Some(a), Some(b)) => same_pose(a, b),
            (None, None) => true,
            _ => false,
        };
        pose && same_pose(&self.extrinsic, &scan.extrinsic) && self.camera == scan.camera && self.camera_frame == scan.camera_frame
    }
}

impl Perception {
    /// Loads the detector named by `detect.weights`; a missing or wrong file is an error
    /// naming the file and what is wrong with it.
    pub fn new(params: &Params) -> anyhow::Result<Self> {
        use anyhow::Context;
        params.validate()?;
        let weights = crate::model::weights::Weights::load(std::path::Path::new(&params.detect.weights)).with_context(|| format!("detect.weights '{}'", params.detect.weights))?;
        let (detector, executor_line) = Detector::load(&weights, &params.detect.executor).with_context(|| format!("detect.weights '{}' on detect.executor '{}'", params.detect.weights, params.detect.executor))?;
        Ok(Perception {
            params: params.clone(),
            colorizer: Colorizer::default(),
            colorize: params.colorize.to_colorize(),
            detector,
            executor_line,
            colouring_warning: params.colorize.check_weights(&weights.provenance),
            weights_provenance: weights.provenance.clone(),
            detect: params.detect.to_detect(),
            refine: params.refine.to_refine(),
            world: World::new(params.map.to_map()?, params.obstacles.to_obstacles(), params.nbv.cull_sigma, params.obstacles.fruit_margin_m).with_obstacle_range(params.obstacles.obstacle_range()),
            nbv: params.nbv.to_nbv()?,
            robot: Robot { t_tool0_camera: params.nbv.t_tool0_camera()?, limits: JointLimits::default(), fov: None },
            scans: 0,
            classes: weights.config.classes.clone(),
            window: None,
            topics: params.input_topics(),
            obstacle_markers: Default::default(),
        })
    }

    /// Takes new parameters from the next scan on (a running node's `ros2 param set`); the map,
    /// the obstacle Gaussians and an open window of scans (coloured as they came) are kept,
    /// the map's fruits back at their detections' estimates when `refine.enabled` goes off.
    /// Only the parameters
    /// [`crate::params::applies_while_running`] names may differ from the current ones: the
    /// error names the first that differs otherwise, or what is invalid, and nothing changes.
    pub fn set_params(&mut self, params: &Params) -> Result<ParamsApplied, crate::params::ParamError> {
        params.validate()?;
        for (now, next) in self.params.entries().into_iter().zip(params.entries()) {
            if now.value != next.value && !crate::params::applies_while_running(&next.name) {
                return Err(crate::params::ParamError::Invalid { key: next.name, reason: "is read at start; restart ff3d with the new value".into() });
            }
        }
        let (map, nbv, t_tool0_camera) = (params.map.to_map()?, params.nbv.to_nbv()?, params.nbv.t_tool0_camera()?);
        self.colorize = params.colorize.to_colorize();
        self.colouring_warning = params.colorize.check_weights(&self.weights_provenance);
        self.detect = params.detect.to_detect();
        self.refine = params.refine.to_refine();
        self.world.map.params = map;
        let mut applied = ParamsApplied::default();
        if params.map.crop_box_m != self.params.map.crop_box_m {
            applied.fruits_outside_crop_box = self.world.remove_outside_crop_box();
        }
        if self.params.refine.enabled && !params.refine.enabled {
            self.world.map.drop_sphere_fits();
        }
        if params.nbv.cull_sigma != self.params.nbv.cull_sigma {
            self.world.set_cull_sigma(params.nbv.cull_sigma);
        }
        self.nbv = nbv;
        self.robot.t_tool0_camera = t_tool0_camera;
        self.params = params.clone();
        Ok(applied)
    }

    /// One scan through every stage. An error names what was wrong with the scan's messages;
    /// the map and obstacles are unchanged then, as they are when the detection fails
    /// (`detection_error`). With
    /// `detect.accumulate_scans` above 1 the scan joins the open window of scans from its
    /// camera pose and is detected with them once the window is full; a scan that cannot join
    /// (the camera moved, or one of the two has no pose) first closes the window, which is
    /// detected then (the output's `detected_scans` and `detections_stamp` say which scans its
    /// detections are of); should that detection fail, the scan still starts the next window.
    pub fn process(&mut self, scan: &ScanInput) -> Result<ScanOutput, String> {
        let mut times = StageTimes::default();
        let stamp = scan.cloud.header.stamp;
        let ColouredScan { lidar, colored, cloud_stats, colorize_stats, decode_ms, colorize_ms } = scan.colour(&mut self.colorizer, &self.colorize).map_err(|e| format!("{}: {e}", e.topic(&self.topics)))?;
        times.decode = decode_ms;
        times.colorize = colorize_ms;
        self.scans += 1;

        let mut out = ScanOutput {
            colored_rgb: colored.rgb.clone(),
            colorize_stats,
            non_finite_points: cloud_stats.non_finite,
            times,
            ..ScanOutput::nothing_yet(stamp, true, &scan.camera_frame)
        };
        match (&scan.pose, self.params.colorize.output_frame.as_str()) {
            (Some(pose), "base") => {
                out.colored_xyz = transform_points(&colored.xyz, pose);
                out.colored_frame = self.params.frames.base.clone();
            }
            _ => out.colored_xyz = colored.xyz.clone(),
        }
        if self.window.as_ref().is_some_and(|w| !w.joins(scan, self.params.detect.window_timeout_s)) {
            let closed = self.window.take().expect("checked");
            if let Err(e) = self.detect_window(closed, &mut out) {
                out.detection_error = Some(format!("detecting the window this scan closed: {e}"));
            }
        }
        let window = self.window.get_or_insert_with(|| OpenWindow { scans: ScanWindow::default(), pose: scan.pose, extrinsic: scan.extrinsic, camera: scan.camera.clone(), camera_frame: scan.camera_frame.clone(), last_stamp: stamp, last_joined: Instant::now() });
        window.scans.add(&lidar, colored);
        window.last_stamp = stamp;
        window.last_joined = Instant::now();
        // One output carries one window's detections: a window this scan fills right after
        // closing another (possible only once `detect.accumulate_scans` was lowered to 1 while
        // a window was open) waits for the next scan or the idle timeout.
        if window.scans.scans >= self.params.detect.accumulate_scans as usize && out.detected_scans == 0 {
            let full = self.window.take().expect("just filled");
            if let Err(e) = self.detect_window(full, &mut out) {
                out.detection_error = Some(match out.detection_error.take() {
                    Some(closed) => format!("{closed}; then {e}"),
                    None => e,
                });
            }
        }
        out.times.total = scan.received.elapsed().as_secs_f64() * 1e3;
        Ok(out)
    }

    /// Detects the open window of scans, if any, as when the next scan could not join it (the
    /// end of a bag): an output of its detections and map update with no scan of its own.
    pub fn flush(&mut self) -> Option<Result<ScanOutput, String>> {
        let window = self.window.take()?;
        let started = Instant::now();
        let mut out = ScanOutput::nothing_yet(window.last_stamp, false, &window.camera_frame);
        Some(self.detect_window(window, &mut out).map(|()| {
            out.times.total = ms(started);
            out
        }))
    }

    /// [`Perception::flush`] once no scan has joined the open window for
    /// `detect.window_timeout_s`: the node calls it while it waits for scans.
    pub fn flush_if_idle(&mut self) -> Option<Result<ScanOutput, String>> {
        let idle = self.window.as_ref()?.last_joined.elapsed().as_secs_f64();
        if idle < self.params.detect.window_timeout_s {
            return None;
        }
        self.flush()
    }

    /// Scans waiting in the open window for their detection.
    pub fn scans_awaiting_detection(&self) -> usize {
        self.window.as_ref().map_or(0, |w| w.scans.scans)
    }

    /// Detect → refine → map, obstacles and NBV (with a pose) for one window of scans.
    fn detect_window(&mut self, window: OpenWindow, out: &mut ScanOutput) -> Result<(), String> {
        let OpenWindow { scans, pose, extrinsic, camera, camera_frame, last_stamp, .. } = window;
        out.detections_frame = camera_frame;
        let n_scans = scans.scans;
        let (lidar, colored) = (scans.lidar, scans.colored);
        let t = Instant::now();
        let input = crate::infer::detector_input(&colored, self.detector.config(), self.params.detect.max_points as usize, self.params.detect.max_range_m);
        let mut detections = self.detector.detect(&input.xyz, &input.rgb, &self.detect).map_err(|e| format!("detector: {e}"))?;
        out.times.detect = ms(t);
        // Every return, coloured or not, in the camera frame, for the sphere fits.
        let t = Instant::now();
        let returns = self.params.refine.enabled.then(|| {
            let mut colour = return_colours(lidar.len(), &colored, &self.refine);
            let t_fill = Instant::now();
            crate::infer::refine::fill_uncoloured(&mut colour, &lidar, [0.0; 3], &self.refine);
            out.times.fill = ms(t_fill);
            let ret_xyz = transform_points(&lidar, &extrinsic);
            let o = extrinsic.translation.vector;
            out.refine_detections = crate::infer::refine::refine_detections(&mut detections, &ret_xyz, &colour, [o.x, o.y, o.z], &self.refine);
            colour
        });
        out.times.refine = ms(t) - out.times.fill;
        out.thinned_from = (input.xyz.len() < input.before_thinning).then_some(input.before_thinning);
        out.outside_detector_grid += input.outside_grid;
        out.beyond_detector_range += input.beyond_range;
        out.detections = detections;
        out.detected_scans = n_scans;
        out.detections_stamp = last_stamp;
        if let Some(t_base_camera) = pose {
            // The planner's frame is this window's camera.
            self.robot.fov = Some(crate::nbv::frame::FieldOfView::from_camera(&camera));
            self.update_world(out, &lidar, returns.as_deref(), &extrinsic, &t_base_camera);
        }
        Ok(())
    }

    /// Map, obstacles and NBV for a scan with a camera pose.
    /// `colour`: what each Lidar return's colour says, when `refine.enabled`.
    fn update_world(&mut self, out: &mut ScanOutput, lidar_xyz: &[[f32; 3]], colour: Option<&[ReturnColour]>, t_camera_lidar: &Iso, t_base_camera: &Iso) {
        let stamp_ns = out.detections_stamp.to_nanos();
        let base: Vec<BaseDetection> = out.detections.iter().map(|d| to_base(d, t_base_camera)).collect();
        let t_base_lidar = t_base_camera * t_camera_lidar;
        let base_xyz = transform_points(lidar_xyz, &t_base_lidar);
        let o = t_base_lidar.translation.vector;
        let returns = ScanReturns { xyz: &base_xyz, colour, origin: [o.x, o.y, o.z] };
        let seen = self.world.observe(&base, &returns, &t_base_camera.translation.vector, stamp_ns, &self.refine);
        out.map_updated = true;
        out.refine_map = seen.refine;
        out.merged_fruits = seen.merged;
        out.outside_crop_box = seen.map.outside_crop_box;
        out.beyond_obstacle_range = seen.beyond_obstacle_range;
        out.non_finite_detections = seen.map.rejected;
        out.detection_fruit_ids = seen.map.fruit_ids;
        out.fruit_points = seen.fruit_points;
        out.times.map = seen.map_ms;
        out.times.refine += seen.refine_ms;
        out.times.obstacles = seen.obstacles_ms;

        let t = Instant::now();
        let fruits = self.world.planner_fruits();
        // The arm's joints are not an input: the IK solution of this camera pose nearest HOME
        // seeds the planner's IK (and is the fallback when nothing else is reachable).
        let tool0 = t_base_camera * self.robot.t_tool0_camera.inverse();
        let current = ur5::nearest_solution(&tool0, &ur5::HOME, &self.robot.limits);
        let joints = current.unwrap_or(ur5::HOME);
        out.nbv = (!fruits.is_empty()).then(|| {
            let mut r = plan(&self.world.field, &fruits, t_base_camera, &joints, &self.robot, &self.nbv);
            if current.is_none() && r.status == crate::nbv::planner::NbvStatus::FallbackCurrent {
                r.reachable = false; // the arm cannot hold the current pose either
            }
            r
        });
        out.times.nbv = ms(t);
        let m = &self.params.markers;
        out.obstacle_markers_due = self.obstacle_markers.due(stamp_ns, m.publish_obstacles, m.obstacle_period_s);
    }

    /// The stamp of the newest map update whose obstacle markers were held back by
    /// `markers.obstacle_period_s`, once no map update has come for that long (wall time): the
    /// node sends them then, so the display ends on the map the scans left.
    pub fn idle_obstacle_markers(&mut self) -> Option<crate::msgs::Time> {
        self.obstacle_markers.idle(self.params.markers.obstacle_period_s).map(crate::msgs::Time::from_nanos)
    }

    /// The same at once: a bag's end, the node's shutdown.
    pub fn pending_obstacle_markers(&mut self) -> Option<crate::msgs::Time> {
        self.obstacle_markers.take_pending().map(crate::msgs::Time::from_nanos)
    }

    /// Forgets the fruit map and the obstacle Gaussians (`~/reset_map`); the next map update
    /// publishes the obstacle markers (or, without one, the idle node the cleared set).
    /// Returns the fruit entries and Gaussians that went.
    pub fn reset_map(&mut self) -> (usize, usize) {
        self.obstacle_markers.reset();
        self.world.clear()
    }

    /// The map's size now: reported fruits, unconfirmed candidates, obstacle Gaussians.
    pub fn map_size(&self) -> (usize, usize, usize) {
        let fruits = self.world.map.confirmed().count();
        (fruits, self.world.map.len() - fruits, self.world.obstacles.len())
    }

    /// Ids of the map fruits, in map order (the planner's result indexes these).
    pub fn fruit_ids(&self) -> Vec<u32> {
        self.world.map.fruits.iter().map(|f| f.id).collect()
    }
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// `f()`, with a panic inside it (wgpu's default error handler panics on a device error, for
/// one) turned into that scan's failure: counted and logged by the caller, which goes on
/// (the node, replay and bench node alike).
pub fn guarded<T>(what: &str, f: impl FnOnce() -> Option<Result<T, String>>) -> Option<Result<T, String>> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|panic| {
        let text = panic.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| panic.downcast_ref::<String>().cloned()).unwrap_or_default();
        Some(Err(format!("{what} panicked: {text}")))
    })
}
