//! Pipeline outputs to ROS messages (the edge: everything before is plain data).

use crate::geometry::{iso_to_pose, quaternion_from_nalgebra};
use crate::msgs::*;
use crate::nbv::planner::NbvResult;
use crate::sensor::pointcloud::build_cloud;

use super::core::{Perception, ScanOutput};

/// Every message one processed scan publishes.
#[derive(Debug, Clone)]
pub struct OutputMessages {
    /// None for a scan that only joined the open window (`detect.accumulate_scans`).
    pub detections: Option<Detection3DArray>,
    /// None for the output of `Perception::flush` (no scan of its own).
    pub colored: Option<PointCloud2>,
    pub fruits: Option<FruitArray>,
    pub markers: Option<MarkerArray>,
    /// Only when the map update was due to publish them (`markers.*`).
    pub obstacle_markers: Option<MarkerArray>,
    pub nbv_goal: Option<PoseStamped>,
    pub nbv: Option<NextBestView>,
}

fn point(v: [f64; 3]) -> Point {
    Point { x: v[0], y: v[1], z: v[2] }
}

fn identity_pose(c: [f64; 3]) -> Pose {
    Pose { position: point(c), orientation: Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 } }
}

pub fn detections_msg(out: &ScanOutput, classes: &[String]) -> Detection3DArray {
    let header = Header::new(out.detections_stamp, &out.detections_frame);
    Detection3DArray {
        header: header.clone(),
        detections: out
            .detections
            .iter()
            .enumerate()
            .map(|(i, d)| Detection3D {
                header: header.clone(),
                results: vec![ObjectHypothesisWithPose {
                    hypothesis: ObjectHypothesis { class_id: classes.get(d.class).cloned().unwrap_or_else(|| d.class.to_string()), score: d.score },
                    pose: PoseWithCovariance { pose: identity_pose(d.center), covariance: [0.0; 36] },
                }],
                bbox: BoundingBox3D { center: identity_pose(d.center), size: Vector3 { x: d.size[0], y: d.size[1], z: d.size[2] } },
                // vision_msgs: the same object keeps its id across messages; the map fruit's
                // id does that (empty: not mapped, e.g. a scan without a camera pose).
                id: out.detection_fruit_ids.get(i).copied().flatten().map_or(String::new(), |id| id.to_string()),
            })
            .collect(),
    }
}

pub fn fruits_msg(p: &Perception, out: &ScanOutput) -> FruitArray {
    let classes = &p.classes;
    FruitArray {
        header: Header::new(out.detections_stamp, &p.params.frames.base),
        fruits: p
            .world
            .map
            .confirmed()
            .map(|f| Fruit {
                id: f.id,
                class_id: classes.get(f.class).cloned().unwrap_or_else(|| f.class.to_string()),
                center: point(f.center),
                diameter: f.diameter,
                size: Vector3 { x: f.size[0], y: f.size[1], z: f.size[2] },
                score: f.score as f32,
                occlusion: f.occlusion as f32,
                observations: f.observations,
                num_points: out.fruit_points.get(&f.id).copied().unwrap_or(0),
                last_seen: Time::from_nanos(f.last_seen),
            })
            .collect(),
    }
}

fn color(r: f32, g: f32, b: f32, a: f32) -> ColorRGBA {
    ColorRGBA { r, g, b, a }
}

/// The marker every marker of an array starts from (the array's header, an identity pose), and
/// the array's first marker: DELETEALL, so markers of fruits or Gaussians gone since go too.
fn marker_array_start(stamp: Time, frame: &str) -> (Marker, Vec<Marker>) {
    let base = Marker { header: Header::new(stamp, frame), pose: identity_pose([0.0; 3]), ..Default::default() };
    let delete_all = Marker { ns: String::new(), id: 0, action: Marker::DELETEALL, ..base.clone() };
    (base, vec![delete_all])
}

/// DELETEALL, a green sphere per fruit (diameter-sized) with its id above it, and an arrow
/// along the NBV camera's optical axis.
pub fn markers_msg(p: &Perception, out: &ScanOutput, nbv: Option<&NbvResult>) -> MarkerArray {
    let (base, mut markers) = marker_array_start(out.detections_stamp, &p.params.frames.base);
    for f in p.world.map.confirmed() {
        markers.push(Marker {
            ns: "fruits".into(),
            id: f.id as i32,
            r#type: Marker::SPHERE,
            action: Marker::ADD,
            pose: identity_pose(f.center),
            scale: Vector3 { x: f.diameter, y: f.diameter, z: f.diameter },
            color: color(0.1, 0.85, 0.2, 0.9),
            ..base.clone()
        });
        // Its id above it, as `~/fruits` and the detections name it.
        markers.push(Marker {
            ns: "fruit_ids".into(),
            id: f.id as i32,
            r#type: Marker::TEXT_VIEW_FACING,
            action: Marker::ADD,
            pose: identity_pose([f.center[0], f.center[1], f.center[2] + 0.5 * f.diameter + 0.02]),
            scale: Vector3 { x: 0.0, y: 0.0, z: 0.03 },
            color: color(1.0, 1.0, 1.0, 0.9),
            text: f.id.to_string(),
            ..base.clone()
        });
    }
    if let Some(r) = nbv {
        let start = r.camera_pose.translation.vector;
        let end = start + r.camera_pose.rotation * nalgebra::Vector3::z() * 0.15;
        markers.push(Marker {
            ns: "nbv".into(),
            id: 0,
            r#type: Marker::ARROW,
            action: Marker::ADD,
            points: vec![point(start.into()), point(end.into())],
            scale: Vector3 { x: 0.012, y: 0.025, z: 0.04 },
            color: if r.reachable { color(0.1, 0.4, 1.0, 1.0) } else { color(1.0, 0.2, 0.1, 1.0) },
            ..base.clone()
        });
    }
    MarkerArray { markers }
}

/// DELETEALL and each obstacle Gaussian as a translucent 2-sigma ellipsoid (none with
/// `markers.publish_obstacles` off). On a topic of their own, so the thousands of them can go out less
/// often than the fruits.
pub fn obstacle_markers_msg(p: &Perception, stamp: Time) -> MarkerArray {
    let (base, mut markers) = marker_array_start(stamp, &p.params.frames.base);
    let gaussians = if p.params.markers.publish_obstacles { p.world.field.gaussians.as_slice() } else { &[] };
    for (i, g) in gaussians.iter().enumerate() {
        markers.push(Marker {
            ns: "obstacles".into(),
            id: i as i32,
            r#type: Marker::SPHERE,
            action: Marker::ADD,
            pose: Pose { position: point(g.mean.into()), orientation: quaternion_from_nalgebra(&g.rotation) },
            scale: Vector3 { x: 4.0 * g.scales.x, y: 4.0 * g.scales.y, z: 4.0 * g.scales.z },
            color: color(0.55, 0.4, 0.2, 0.25),
            ..base.clone()
        });
    }
    MarkerArray { markers }
}

pub fn nbv_msgs(p: &Perception, out: &ScanOutput, r: &NbvResult) -> (PoseStamped, NextBestView) {
    let header = Header::new(out.detections_stamp, &p.params.frames.base);
    let pose = iso_to_pose(&r.camera_pose);
    let ids = p.fruit_ids();
    (
        PoseStamped { header: header.clone(), pose },
        NextBestView {
            header,
            camera_pose: pose,
            information_gain_before: r.ig_before,
            information_gain_after: r.ig_after,
            fruit_ids: r.targets.iter().map(|i| ids[*i]).collect(),
            occlusion_before: r.occlusion_before.clone(),
            occlusion_after: r.occlusion_after.clone(),
            reachable: r.reachable,
            joint_positions: r.joints,
            iterations: r.iterations,
        },
    )
}

/// All of a scan's messages.
pub fn output_messages(p: &Perception, out: &ScanOutput) -> OutputMessages {
    let colored = out.has_scan.then(|| build_cloud(Header::new(out.stamp, &out.colored_frame), &out.colored_xyz, None, Some(&out.colored_rgb)));
    let detections = (out.detected_scans > 0).then(|| detections_msg(out, &p.classes));
    let (fruits, markers, nbv_goal, nbv) = if out.map_updated {
        let (goal, nbv) = match &out.nbv {
            Some(r) => {
                let (g, n) = nbv_msgs(p, out, r);
                (Some(g), Some(n))
            }
            None => (None, None),
        };
        (Some(fruits_msg(p, out)), Some(markers_msg(p, out, out.nbv.as_ref())), goal, nbv)
    } else {
        (None, None, None, None)
    };
    let obstacle_markers = out.obstacle_markers_due.then(|| obstacle_markers_msg(p, out.detections_stamp));
    OutputMessages { detections, colored, fruits, markers, obstacle_markers, nbv_goal, nbv }
}

/// `diagnostic_msgs/DiagnosticArray` with one status of key/value figures.
pub fn diagnostics_msg(stamp: Time, node_name: &str, level: u8, message: &str, values: &[(String, String)]) -> DiagnosticArray {
    DiagnosticArray {
        header: Header::new(stamp, ""),
        status: vec![DiagnosticStatus {
            level,
            name: format!("{node_name}: pipeline"),
            message: message.into(),
            hardware_id: String::new(),
            values: values.iter().map(|(k, v)| KeyValue { key: k.clone(), value: v.clone() }).collect(),
        }],
    }
}
