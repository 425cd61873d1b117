//! `ff3d replay`: the node's pipeline on a bag. Messages are fed in log-time order, every
//! synchronized scan is processed at once (no drops: offline there is time), and the inputs
//! plus every output topic go into an MCAP that Foxglove and `ros2 bag play` open.

use std::collections::BTreeMap;
use std::path::Path;

use crate::bag::{BagReader, BagWriter, QosKind};
use crate::msgs::{DiagnosticStatus, FruitArray, PoseStamped, TFMessage, TransformStamped};
use crate::params::Params;
use crate::trial::{score_map, MapScore};

use super::convert::{diagnostics_msg, output_messages};
use super::core::{InputCounters, InputStage, Perception, StageTimes};
use crate::infer::refine::RefineStats;

#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ReplayReport {
    pub bag: String,
    pub out: String,
    /// Which detector executor ran, and why.
    pub executor: String,
    /// Set when the weight file records a training colouring other than `colorize.*`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub colouring_warning: Option<String>,
    /// Set when no scan was made and the bag has the camera image only in the other
    /// transport (`topics.image_transport`): what to set.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub image_transport_hint: Option<String>,
    /// Set when no scan was made: each input the bag has no topic for, with the bag's topics
    /// of its type.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub missing_inputs: Vec<String>,
    pub messages_in: u64,
    pub messages_out: u64,
    pub scans: u64,
    pub detections: u64,
    /// Detections per detector run, in order: one run a scan, or a window of
    /// `detect.accumulate_scans` scans from one camera pose.
    pub detections_per_scan: Vec<usize>,
    pub detector_runs: u64,
    /// Scans the bag ended with in an unfinished window, detected together at its end.
    pub scans_in_last_window: u64,
    /// Map fruits reported (`map.min_observations` reached) and the candidates besides.
    pub fruits: usize,
    pub candidate_fruits: usize,
    pub obstacle_gaussians: usize,
    pub nbv_plans: u64,
    /// Scans thinned to detect.max_points before detection.
    pub thinned_scans: u64,
    /// Lidar points with a NaN or infinite coordinate, left out (summed over the scans).
    pub non_finite_points: u64,
    /// Detector input points beyond its grid's reach (about 5 km at 1 cm voxels: a corrupt
    /// cloud), left out of detection (summed over the scans).
    pub points_outside_detector_grid: u64,
    /// Detector input farther than `detect.max_range_m` from the camera, not detected.
    pub points_beyond_detector_range: u64,
    /// Sphere refinement (`refine.enabled`), summed over the scans: of the detections, and of
    /// the map fruits each scan detected.
    pub refine_detections: RefineStats,
    pub refine_map: RefineStats,
    /// Map fruits merged into an older entry of the same fruit (summed over the scans).
    pub merged_fruits: u64,
    /// Detections not mapped, their centre outside `map.crop_box_m` (summed over the scans).
    pub outside_crop_box: u64,
    /// `/tf` transforms base → camera written from the camera poses, for a bag with no `/tf`.
    pub tf_from_camera_pose: u64,
    /// Lidar returns that grew no obstacle, beyond `obstacles.max_range_m`.
    pub beyond_obstacle_range: u64,
    /// Detections not mapped, a non-finite centre, size or score (summed over the scans).
    pub non_finite_detections: u64,
    pub nbv_reachable: u64,
    /// Median milliseconds per stage over the scans.
    pub median_ms: StageTimes,
    pub inputs: InputCounters,
    /// Scans whose processing failed, by reason.
    pub failed_scans: BTreeMap<String, u64>,
    /// Messages the input bag held on this node's output topics (an earlier run's outputs, as
    /// in a bag recorded on the robot with `ros2 bag record -a`), copied under
    /// [`RECORDED_PREFIX`] so they are kept beside, not mixed with, this run's.
    pub recorded_outputs: u64,
    /// The map against `/ff3d/ground_truth` (the last truth message), when the bag has one.
    pub accuracy: Option<MapScore>,
    pub read_error: Option<String>,
}

fn median_times(all: &[StageTimes]) -> StageTimes {
    let med = |f: &dyn Fn(&StageTimes) -> f64| {
        let mut v: Vec<f64> = all.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    StageTimes {
        decode: med(&|t| t.decode),
        colorize: med(&|t| t.colorize),
        detect: med(&|t| t.detect),
        fill: med(&|t| t.fill),
        refine: med(&|t| t.refine),
        map: med(&|t| t.map),
        obstacles: med(&|t| t.obstacles),
        nbv: med(&|t| t.nbv),
        total: med(&|t| t.total),
    }
}

/// Where replay copies the input bag's messages on its own output topics.
pub const RECORDED_PREFIX: &str = "/recorded";

/// The topic an input message goes to when copied: unchanged, or under [`RECORDED_PREFIX`]
/// when it is on one of `own_topics` (an earlier run's output) or already under the prefix
/// (so a replay of a replay of a replay gives `/recorded/recorded/…`, never a shared channel).
pub fn copied_topic(topic: &str, own_topics: &[String]) -> Option<String> {
    let recorded = topic.strip_prefix(RECORDED_PREFIX).is_some_and(|rest| rest.starts_with('/'));
    (recorded || own_topics.iter().any(|t| t == topic)).then(|| format!("{RECORDED_PREFIX}/{}", topic.trim_start_matches('/')))
}

/// Replays `input` into `output`; `progress(messages read)`.
pub fn replay(input: &Path, output: &Path, params: &Params, copy_inputs: bool, mut progress: impl FnMut(u64)) -> anyhow::Result<ReplayReport> {
    let mut perception = Perception::new(params)?;
    let mut inputs = InputStage::new(params)?;
    let reader = BagReader::open(input)?;
    crate::bag::ensure_not_input(input, output)?;
    if let Some(dir) = output.parent() {
        std::fs::create_dir_all(dir).ok();
    }
    let mut writer = BagWriter::create(output)?;
    let mut report = ReplayReport { bag: input.display().to_string(), out: output.display().to_string(), executor: perception.executor_line.clone(), colouring_warning: perception.colouring_warning.clone(), ..Default::default() };
    let topics = params.topics.clone();
    let resolve = |t: &str| params.resolve_topic(t);
    let mut times: Vec<StageTimes> = Vec::new();
    let mut truth: Option<FruitArray> = None;
    let mut last_log_ns = 0u64;
    // The topics replay writes itself but /diagnostics, which many nodes share.
    let ground_truth_topic = resolve(&topics.ground_truth);
    let own_topics: Vec<String> = [&topics.detections, &topics.colored_points, &topics.fruits, &topics.markers, &topics.obstacle_markers, &topics.nbv_goal, &topics.nbv].iter().map(|t| resolve(t)).collect();

    // One output of the pipeline: a scan's, or the last window's (`Perception::flush`).
    let emit = |result: Result<super::core::ScanOutput, String>, log_ns: u64, perception: &Perception, writer: &mut BagWriter, report: &mut ReplayReport, times: &mut Vec<StageTimes>| -> anyhow::Result<()> {
        match result {
            Ok(out) => {
                if let Some(e) = &out.detection_error {
                    super::core::count_reason(&mut report.failed_scans, e.clone(), 1);
                }
                let msgs = output_messages(perception, &out);
                report.scans += u64::from(out.has_scan);
                if out.detected_scans > 0 {
                    report.detections += out.detections.len() as u64;
                    report.detections_per_scan.push(out.detections.len());
                    report.detector_runs += 1;
                    // Median latencies are of the outputs the detector ran for.
                    times.push(out.times);
                }
                report.thinned_scans += u64::from(out.thinned_from.is_some());
                report.non_finite_points += out.non_finite_points as u64;
                report.points_outside_detector_grid += out.outside_detector_grid as u64;
                report.points_beyond_detector_range += out.beyond_detector_range as u64;
                report.refine_detections.add(&out.refine_detections);
                report.refine_map.add(&out.refine_map);
                report.merged_fruits += out.merged_fruits as u64;
                report.outside_crop_box += out.outside_crop_box as u64;
                report.beyond_obstacle_range += out.beyond_obstacle_range as u64;
                report.non_finite_detections += out.non_finite_detections as u64;
                // Outputs are stamped as the cloud; logged just after the input that completed the scan.
                let t = log_ns + 1;
                if let Some(m) = &msgs.detections {
                    writer.write(&resolve(&topics.detections), QosKind::Reliable, t, m)?;
                }
                if let Some(m) = &msgs.colored {
                    writer.write(&resolve(&topics.colored_points), QosKind::Reliable, t, m)?;
                }
                if let Some(m) = &msgs.fruits {
                    writer.write(&resolve(&topics.fruits), QosKind::Reliable, t, m)?;
                }
                if let Some(m) = &msgs.markers {
                    writer.write(&resolve(&topics.markers), QosKind::Reliable, t, m)?;
                }
                if let Some(m) = &msgs.obstacle_markers {
                    writer.write(&resolve(&topics.obstacle_markers), QosKind::Reliable, t, m)?;
                }
                if let (Some(g), Some(n)) = (&msgs.nbv_goal, &msgs.nbv) {
                    report.nbv_plans += 1;
                    report.nbv_reachable += u64::from(n.reachable);
                    writer.write(&resolve(&topics.nbv_goal), QosKind::Reliable, t, g)?;
                    writer.write(&resolve(&topics.nbv), QosKind::Reliable, t, n)?;
                }
                let mut values: Vec<(String, String)> = [
                    ("latency_ms.decode", out.times.decode),
                    ("latency_ms.colorize", out.times.colorize),
                    ("latency_ms.detect", out.times.detect),
                    ("latency_ms.fill", out.times.fill),
                    ("latency_ms.refine", out.times.refine),
                    ("latency_ms.map", out.times.map),
                    ("latency_ms.obstacles", out.times.obstacles),
                    ("latency_ms.nbv", out.times.nbv),
                    ("latency_ms.total", out.times.total),
                ]
                .iter()
                .map(|(k, v)| (k.to_string(), format!("{v:.3}")))
                .collect();
                // WARN on what makes the node's status WARN, so a diagnostics panel shows it.
                let mut problems = Vec::new();
                if let Some(e) = &out.detection_error {
                    problems.push(format!("detection failed: {e}"));
                }
                if out.non_finite_detections > 0 {
                    problems.push(format!("{} detection(s) with a non-finite centre, size or score", out.non_finite_detections));
                }
                if out.outside_detector_grid > 0 {
                    problems.push(format!("{} point(s) beyond the detector grid's reach", out.outside_detector_grid));
                }
                values.extend([("detections_non_finite".to_string(), out.non_finite_detections.to_string()), ("points_outside_detector_grid".to_string(), out.outside_detector_grid.to_string())]);
                let (level, message) = if problems.is_empty() { (DiagnosticStatus::OK, "replay".to_string()) } else { (DiagnosticStatus::WARN, format!("replay; {}", problems.join("; "))) };
                writer.write(&resolve(&topics.diagnostics), QosKind::Reliable, t, &diagnostics_msg(out.stamp, &params.node.name, level, &message, &values))?;
            }
            Err(e) => {
                super::core::count_reason(&mut report.failed_scans, e, 1);
            }
        }
        Ok(())
    };
    let handle = |scans: Vec<super::core::ScanInput>, log_ns: u64, perception: &mut Perception, writer: &mut BagWriter, report: &mut ReplayReport, times: &mut Vec<StageTimes>| -> anyhow::Result<()> {
        for scan in scans {
            let result = super::core::guarded("the scan", || Some(perception.process(&scan))).expect("a result");
            emit(result, log_ns, perception, writer, report, times)?;
        }
        Ok(())
    };

    // Viewers place the camera-frame outputs (the detections) in base_link through /tf. A bag
    // recorded on the robot has the robot's; one with only the camera pose (the simulator's)
    // gets /tf from it, base → camera, so the output shows whole in Foxglove or RViz.
    let channels = reader.channels();
    let tf_from_pose = !channels.iter().any(|c| c.topic == "/tf");
    for item in reader.messages(&[])? {
        let msg = match item {
            Ok(m) => m,
            Err(e) => {
                report.read_error = Some(e.to_string());
                break;
            }
        };
        report.messages_in += 1;
        progress(report.messages_in);
        last_log_ns = msg.log_time_ns;
        let ch = &msg.channel;
        if tf_from_pose && ch.topic == inputs.topics.camera_pose {
            // One that does not decode or is no rotation is the input stage's to count.
            if let Ok((pose, iso)) = msg.decode::<PoseStamped>().map_err(|e| e.to_string()).and_then(|p| crate::geometry::pose_to_iso(&p.pose).map(|iso| (p, iso)).map_err(|e| e.to_string())) {
                let mut header = pose.header.clone();
                if header.frame_id.is_empty() {
                    header.frame_id = params.frames.base.clone();
                }
                let tf = TFMessage { transforms: vec![TransformStamped { header, child_frame_id: inputs.camera_frame().to_string(), transform: crate::geometry::iso_to_transform(&iso) }] };
                writer.write("/tf", QosKind::Reliable, msg.log_time_ns, &tf)?;
                report.tf_from_camera_pose += 1;
            }
        }
        if copy_inputs {
            if let Some(topic) = copied_topic(&ch.topic, &own_topics) {
                writer.copy_as(&msg, &topic)?;
                report.recorded_outputs += 1;
            } else {
                writer.copy(&msg)?;
            }
        }
        let topic = ch.topic.as_str();
        if topic == ground_truth_topic {
            match msg.decode::<FruitArray>() {
                Ok(t) => truth = Some(t),
                Err(e) => inputs.counters.reject(topic, e),
            }
        }
        let scans = inputs.push_bag_message(&msg);
        handle(scans, msg.log_time_ns, &mut perception, &mut writer, &mut report, &mut times)?;
    }
    let scans = inputs.flush();
    handle(scans, last_log_ns, &mut perception, &mut writer, &mut report, &mut times)?;
    // Scans still waiting for their detection (`detect.accumulate_scans`) when the bag ends.
    report.scans_in_last_window = perception.scans_awaiting_detection() as u64;
    if let Some(result) = super::core::guarded("the last window's detection", || perception.flush()) {
        emit(result, last_log_ns, &perception, &mut writer, &mut report, &mut times)?;
    }
    // The obstacle markers the period held back since the last that went out: the map the bag left.
    if let Some(stamp) = perception.pending_obstacle_markers() {
        writer.write(&resolve(&topics.obstacle_markers), QosKind::Reliable, last_log_ns + 1, &super::convert::obstacle_markers_msg(&perception, stamp))?;
    }
    report.inputs = inputs.counters_now();
    (report.fruits, report.candidate_fruits, report.obstacle_gaussians) = perception.map_size();
    report.median_ms = median_times(&times);
    report.accuracy = truth.map(|t| {
        let truth: Vec<([f64; 3], f64)> = t.fruits.iter().map(|f| ([f.center.x, f.center.y, f.center.z], f.diameter)).collect();
        score_map(&truth, perception.world.map.confirmed())
    });
    if report.scans == 0 {
        report.image_transport_hint = super::core::image_transport_hint(&channels, params);
        report.missing_inputs = super::core::missing_inputs(&channels, &inputs.topics, params);
    }
    report.messages_out = writer.message_count();
    writer.finish()?;
    Ok(report)
}
