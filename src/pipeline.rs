//! Bag-level processing: `ff3d colorize` copies a bag and adds the coloured cloud of every
//! synchronized (cloud, image, pose) set.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use crate::bag::{BagError, BagReader, BagWriter, QosKind};
use crate::geometry::{pose_to_iso, Iso, StaticTfTree};
use crate::msgs::{CameraInfo, Header, Image, PointCloud2, PoseStamped, TFMessage};
use crate::params::Params;
use crate::sensor::camera::CameraModel;
use crate::sensor::colorize::{transform_points, ColorizeStats};
use crate::sensor::image::decode_image;
use crate::sensor::pointcloud::{build_cloud, read_points};
use crate::sensor::sync::{ApproxSync, SyncEvent, SyncStats};

/// What a colorize run did, for the summary table and `--json`.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ColorizeReport {
    pub messages_in: u64,
    pub messages_out: u64,
    pub clouds_colored: u64,
    pub points: ColorizeStats,
    pub non_finite_points: u64,
    pub sync: SyncStats,
    /// Messages that could not be used, by topic and reason.
    pub rejected: BTreeMap<String, u64>,
    /// Clouds coloured with the parameter extrinsic because /tf_static had none (yet).
    pub extrinsic_from_params: u64,
    /// Set when the bag was damaged: the error, after which reading stopped.
    pub read_error: Option<String>,
}

impl ColorizeReport {
    fn reject(&mut self, topic: &str, reason: impl std::fmt::Display) {
        *self.rejected.entry(format!("{topic}: {reason}")).or_default() += 1;
    }
}

type Cloud = (u64, Arc<PointCloud2>);

/// Colours every synchronized scan of `input` and writes all input messages plus the
/// coloured clouds to `output`. `progress` is called with the number of messages read.
/// Errors that stop a bag run (damage inside the bag does not: it ends the read and is
/// reported in [`ColorizeReport::read_error`]).
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Bag(#[from] BagError),
    #[error("invalid parameters: {0}")]
    Params(#[from] crate::params::ParamError),
}

pub fn colorize_bag(input: &Path, output: &Path, params: &Params, mut progress: impl FnMut(u64)) -> Result<ColorizeReport, PipelineError> {
    params.validate()?;
    let reader = BagReader::open(input)?;
    let mut writer = BagWriter::create(output)?;
    let mut report = ColorizeReport::default();
    let topics = &params.topics;
    let mut tf = StaticTfTree::default();
    let mut camera: Option<CameraModel> = None;
    let mut sync: ApproxSync<Cloud, Arc<Image>, Iso> =
        ApproxSync::new(params.sync.slop_s, params.sync.require_pose, params.sync.max_pending as usize);
    let colorize_params = params.colorize.to_colorize();
    let fallback_extrinsic = params.extrinsic_iso().map_err(|e| crate::params::ParamError::Invalid {
        key: "extrinsic.rotation".into(),
        reason: e.to_string(),
    })?;

    let mut colorizer = crate::sensor::colorize::Colorizer::default();
    let mut handle = |events: Vec<SyncEvent<Cloud, Arc<Image>, Iso>>,
                      report: &mut ColorizeReport,
                      writer: &mut BagWriter,
                      tf: &StaticTfTree,
                      camera: &Option<CameraModel>|
     -> Result<(), BagError> {
        for event in events {
            let m = match event {
                SyncEvent::Matched(m) => m,
                SyncEvent::Dropped { .. } => continue, // counted in sync stats
            };
            let (log_time, cloud) = &m.cloud.value;
            let Some(camera) = camera else {
                report.reject(&topics.lidar, "no CameraInfo received yet");
                continue;
            };
            let image = match decode_image(&m.image.value) {
                Ok(i) => i,
                Err(e) => {
                    report.reject(&topics.image, e);
                    continue;
                }
            };
            let (points, cloud_stats) = match read_points(cloud) {
                Ok(p) => p,
                Err(e) => {
                    report.reject(&topics.lidar, e);
                    continue;
                }
            };
            report.non_finite_points += cloud_stats.non_finite as u64;
            let lidar_frame = if cloud.header.frame_id.is_empty() { params.frames.lidar.as_str() } else { cloud.header.frame_id.as_str() };
            let extrinsic = match params.extrinsic.source.as_str() {
                "tf_static" => match tf.lookup(&params.frames.camera, lidar_frame) {
                    Ok(t) => t,
                    Err(_) => {
                        report.extrinsic_from_params += 1;
                        fallback_extrinsic
                    }
                },
                _ => fallback_extrinsic,
            };
            let (colored, stats) = match colorizer.run(&points.xyz, &extrinsic, camera, &image, &colorize_params) {
                Ok(c) => c,
                Err(e) => {
                    report.reject(&topics.image, e);
                    continue;
                }
            };
            report.points.input += stats.input;
            report.points.colored += stats.colored;
            report.points.behind += stats.behind;
            report.points.outside += stats.outside;
            report.points.occluded += stats.occluded;
            let (xyz, frame) = match (&m.pose, params.colorize.output_frame.as_str()) {
                (Some(pose), "base") => (transform_points(&colored.xyz, &pose.value), params.frames.base.as_str()),
                _ => (colored.xyz, params.frames.camera.as_str()),
            };
            let out = build_cloud(Header::new(cloud.header.stamp, frame), &xyz, None, Some(&colored.rgb));
            writer.write(&params.resolve_topic(&topics.colored_points), QosKind::SensorData, *log_time, &out)?;
            report.clouds_colored += 1;
        }
        Ok(())
    };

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
        let ch = &msg.channel;
        writer.copy(&msg)?;
        let topic = ch.topic.as_str();
        let events = if topic == topics.tf_static {
            match msg.decode::<TFMessage>().map_err(|e| e.to_string()).and_then(|m| tf.add_message(&m).map_err(|e| e.to_string())) {
                Ok(()) => Vec::new(),
                Err(e) => {
                    report.reject(topic, e);
                    Vec::new()
                }
            }
        } else if topic == topics.camera_info {
            match msg.decode::<CameraInfo>().map_err(|e| e.to_string()).and_then(|i| CameraModel::from_camera_info(&i).map_err(|e| e.to_string())) {
                Ok(c) => camera = Some(c),
                Err(e) => report.reject(topic, e),
            }
            Vec::new()
        } else if topic == topics.image {
            match msg.decode::<Image>() {
                Ok(img) => sync.push_image(img.header.stamp.to_nanos(), Arc::new(img)),
                Err(e) => {
                    report.reject(topic, e);
                    Vec::new()
                }
            }
        } else if topic == topics.camera_pose {
            match msg.decode::<PoseStamped>().map_err(|e| e.to_string()).and_then(|p| {
                pose_to_iso(&p.pose).map(|iso| (p.header.stamp.to_nanos(), iso)).map_err(|e| e.to_string())
            }) {
                Ok((stamp, iso)) => sync.push_pose(stamp, iso),
                Err(e) => {
                    report.reject(topic, e);
                    Vec::new()
                }
            }
        } else if topic == topics.lidar {
            match msg.decode::<PointCloud2>() {
                Ok(c) => sync.push_cloud(c.header.stamp.to_nanos(), (msg.log_time_ns, Arc::new(c))),
                Err(e) => {
                    report.reject(topic, e);
                    Vec::new()
                }
            }
        } else {
            Vec::new()
        };
        handle(events, &mut report, &mut writer, &tf, &camera)?;
    }
    let events = sync.flush();
    handle(events, &mut report, &mut writer, &tf, &camera)?;
    report.sync = sync.stats;
    report.messages_out = writer.message_count();
    writer.finish()?;
    Ok(report)
}
