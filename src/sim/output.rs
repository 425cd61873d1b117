//! What the simulator writes: MCAP bags (the robot's topics plus `/ff3d/ground_truth`),
//! training sets, and pictures.

use std::path::Path;

use nalgebra::{Isometry3, Point3};
use serde::Serialize;

use super::scenario::{Session, View};
use crate::bag::{BagError, BagWriter, QosKind};
use crate::geometry::{iso_to_pose, iso_to_transform};
use crate::msgs::{Fruit, FruitArray, Header, Point, PoseStamped, TFMessage, Time, TransformStamped, Vector3};
use crate::params::Params;
use crate::sensor::colorize::{colorize, ColoredPoints, ColorizeStats};
use crate::sensor::image::RgbImage;
use crate::sensor::pointcloud::build_cloud;

/// Simulated time of the first message; views are 2 s apart (the arm moves between them).
pub const START_NS: u64 = 1_750_000_000_000_000_000;
pub const VIEW_INTERVAL_NS: u64 = 2_000_000_000;

pub fn view_stamp_ns(view: usize) -> u64 {
    START_NS + 100_000_000 + view as u64 * VIEW_INTERVAL_NS
}

/// The ground truth of a view as a FruitArray in the base frame.
pub fn truth_message(view: &View, frame: &str) -> FruitArray {
    let stamp = Time::from_nanos(view_stamp_ns(view.index));
    FruitArray {
        header: Header::new(stamp, frame),
        fruits: view
            .truth
            .iter()
            .map(|t| Fruit {
                id: t.id,
                class_id: "apple".into(),
                center: Point { x: t.centre_base[0], y: t.centre_base[1], z: t.centre_base[2] },
                diameter: t.diameter,
                size: Vector3 { x: t.diameter, y: t.diameter, z: t.diameter },
                score: 1.0,
                occlusion: t.occlusion as f32,
                observations: u32::from(t.lidar_points > 0),
                num_points: t.lidar_points,
                last_seen: stamp,
            })
            .collect(),
    }
}

/// Writes a camera image as `topics.image_transport` says: an rgb8 Image on `topics.image`, or
/// a JPEG CompressedImage on `topics.image/compressed`.
pub fn write_camera_image(w: &mut BagWriter, params: &Params, log_time_ns: u64, image: &RgbImage, header: Header) -> Result<(), BagError> {
    let topic = params.image_topic();
    match params.topics.image_transport.as_str() {
        "compressed" => {
            let msg = image.to_jpeg_msg(header).map_err(|e| BagError::Encode { topic: topic.clone(), reason: e.to_string() })?;
            w.write(&topic, QosKind::SensorData, log_time_ns, &msg)
        }
        _ => w.write(&topic, QosKind::SensorData, log_time_ns, &image.to_msg(header)),
    }
}

/// Writes a session's views as a bag with the robot's topics (names from `params`, resolved as
/// the node resolves them).
pub fn write_bag(session: &Session, views: &[View], params: &Params, path: &Path) -> Result<u64, BagError> {
    let topics = params.input_topics();
    let frames = &params.frames;
    let mut w = BagWriter::create(path)?;
    let tf = TFMessage {
        transforms: vec![TransformStamped {
            header: Header::new(Time::from_nanos(START_NS), &frames.camera),
            child_frame_id: frames.lidar.clone(),
            transform: iso_to_transform(&session.t_camera_lidar_published),
        }],
    };
    w.write(&topics.tf_static, QosKind::Latched, START_NS, &tf)?;
    for view in views {
        let t = view_stamp_ns(view.index);
        let stamp = Time::from_nanos(t);
        let cam_header = Header::new(stamp, &frames.camera);
        w.write(&topics.camera_info, QosKind::Reliable, t + 1_000_000, &session.camera.to_camera_info(cam_header.clone()))?;
        write_camera_image(&mut w, params, t + 2_000_000, &view.render.image, cam_header)?;
        let pose = PoseStamped { header: Header::new(stamp, &frames.base), pose: iso_to_pose(&view.t_base_camera) };
        w.write(&topics.camera_pose, QosKind::Reliable, t + 2_500_000, &pose)?;
        let cloud = build_cloud(Header::new(stamp, &frames.lidar), &view.lidar.points, Some(&view.lidar.intensity), None);
        w.write(&topics.lidar, QosKind::SensorData, t + 3_000_000, &cloud)?;
        w.write(&params.resolve_topic(&params.topics.ground_truth), QosKind::Reliable, t + 3_500_000, &truth_message(view, &frames.base))?;
    }
    let n = w.message_count();
    w.finish()?;
    Ok(n)
}

/// Colours a view's Lidar points the way the robot does: with the published extrinsic.
pub fn colorize_view(session: &Session, view: &View, params: &Params) -> (ColoredPoints, ColorizeStats) {
    let image = delivered_image(&view.render.image, params).expect("a simulated image encodes as JPEG and decodes back");
    colorize(&view.lidar.points, &session.t_camera_lidar_published, &session.camera, &image, &params.colorize.to_colorize())
        .expect("the simulated image matches its camera")
}

/// A rendered camera image as the node receives it: the render itself, or with
/// `topics.image_transport: compressed` the render through JPEG at quality 95 (what `ff3d sim`
/// records) and back, so trials and training sets see the compression the robot's images have.
pub fn delivered_image<'a>(image: &'a RgbImage, params: &Params) -> Result<std::borrow::Cow<'a, RgbImage>, crate::sensor::image::ImageError> {
    if params.topics.image_transport != "compressed" {
        return Ok(std::borrow::Cow::Borrowed(image));
    }
    let msg = image.to_jpeg_msg(Header::default())?;
    crate::sensor::image::decode_compressed(&msg, Some((image.width, image.height))).map(std::borrow::Cow::Owned)
}

/// Points this near a fruit's sphere count as the fruit's own in the occlusion estimate
/// (about 2.5σ of the simulated range noise).
pub const OCCLUSION_MARGIN_M: f64 = 0.05;

/// One labelled box of the training format.
#[derive(Debug, Serialize)]
pub struct LabelBox {
    pub class: String,
    pub center: [f64; 3],
    pub size: [f64; 3],
    pub diameter: f64,
    pub occlusion: f64,
    /// The paper's estimate of the same ratio from the voxelized scan (what a real labelled
    /// scan gets), for comparison with the render's exact value.
    pub occlusion_voxel_estimate: Option<f64>,
    /// Coloured points inside the fruit (radius + 1 cm).
    pub num_points: u32,
    /// Hidden (uncoloured) points inside it, from `NAME.hidden.bin`.
    pub hidden_points: u32,
}

/// Writes one scan of the training format: `NAME.bin` (f32 little-endian x y z r g b per
/// point, camera optical frame, rgb in 0..1) and `NAME.json` (boxes in the same frame).
pub fn write_training_scan(dir: &Path, name: &str, session: &Session, view: &View, params: &Params) -> std::io::Result<usize> {
    let (colored, _) = colorize_view(session, view, params);
    let mut bin = Vec::with_capacity(colored.xyz.len() * 24);
    for (p, c) in colored.xyz.iter().zip(&colored.rgb) {
        for v in p {
            bin.extend_from_slice(&v.to_le_bytes());
        }
        for v in c {
            bin.extend_from_slice(&(*v as f32 / 255.0).to_le_bytes());
        }
    }
    std::fs::write(dir.join(format!("{name}.bin")), bin)?;
    // The returns the camera could not see, for a detector trained with them (`hidden_points_rgb`).
    let hidden: Vec<u8> = colored.hidden_xyz.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(dir.join(format!("{name}.hidden.bin")), hidden)?;
    let boxes: Vec<LabelBox> = view
        .truth
        .iter()
        .filter(|t| t.lidar_points > 0)
        .map(|t| {
            let c = t.centre_camera;
            let r2 = (t.diameter / 2.0 + 0.01).powi(2);
            let is_inside = |p: &&[f32; 3]| (0..3).map(|k| (p[k] as f64 - c[k]).powi(2)).sum::<f64>() <= r2;
            let inside = colored.xyz.iter().filter(is_inside).count();
            let hidden_inside = colored.hidden_xyz.iter().filter(is_inside).count();
            let estimate = crate::train::occlusion::estimate_occlusion(&colored.xyz, c, t.diameter / 2.0, &session.camera, 0.01, OCCLUSION_MARGIN_M);
            LabelBox { class: "apple".into(), center: c, size: [t.diameter; 3], diameter: t.diameter, occlusion: t.occlusion, occlusion_voxel_estimate: estimate, num_points: inside as u32, hidden_points: hidden_inside as u32 }
        })
        .collect();
    let m = &session.camera;
    let labels = serde_json::json!({
        "frame": params.frames.camera,
        "points": colored.xyz.len(),
        "hidden_points": colored.hidden_xyz.len(),
        "boxes": boxes,
        "camera": { "width": m.width, "height": m.height, "k": [m.fx, 0.0, m.cx, 0.0, m.fy, m.cy, 0.0, 0.0, 1.0] },
        "t_base_camera": view.t_base_camera.to_homogeneous().transpose().as_slice().chunks(4).map(|r| r.to_vec()).collect::<Vec<_>>(),
    });
    std::fs::write(dir.join(format!("{name}.json")), serde_json::to_string_pretty(&labels).expect("labels are JSON"))?;
    Ok(colored.xyz.len())
}

fn save_png(path: &Path, img: &RgbImage) -> Result<(), String> {
    image::save_buffer(path, &img.data, img.width, img.height, image::ExtendedColorType::Rgb8).map_err(|e| format!("{}: {e}", path.display()))
}

fn draw_circle(img: &mut RgbImage, cx: f64, cy: f64, r: f64, rgb: [u8; 3]) {
    let steps = (r * 8.0).max(32.0) as usize;
    for s in 0..steps {
        let a = std::f64::consts::TAU * s as f64 / steps as f64;
        for dr in [-0.5, 0.5, 1.5] {
            let (x, y) = (cx + (r + dr) * a.cos(), cy + (r + dr) * a.sin());
            if x >= 0.0 && y >= 0.0 && (x as u32) < img.width && (y as u32) < img.height {
                img.set_pixel(x as u32, y as u32, rgb);
            }
        }
    }
}

/// Writes `view_K_camera.png` (the image with ground-truth circles: yellow visible,
/// magenta occluded over half) and `view_K_cloud.png` (the coloured cloud seen from 35°
/// to the side, with the same circles).
pub fn write_pictures(dir: &Path, session: &Session, view: &View, params: &Params) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let cam = &session.camera;
    let mut img = view.render.image.clone();
    let mark = |t: &super::sensors::AppleTruth| if t.occlusion > 0.5 { [255, 0, 255] } else { [255, 230, 0] };
    for t in &view.truth {
        let c = t.centre_camera;
        if let Some((u, v)) = cam.project(c, 0.05) {
            draw_circle(&mut img, u, v, cam.fx * t.diameter / 2.0 / c[2] + 3.0, mark(t));
        }
    }
    save_png(&dir.join(format!("view_{}_camera.png", view.index)), &img)?;

    // The cloud from a virtual camera swung 35° about the canopy centre.
    let (colored, _) = colorize_view(session, view, params);
    let target = session.canopy_centre();
    let eye_now = Point3::from(view.t_base_camera.translation.vector);
    let swing = nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), 35f64.to_radians());
    let eye = target + swing * (eye_now - target) * 1.25 + nalgebra::Vector3::new(0.0, 0.0, 0.25);
    let virtual_cam: Isometry3<f64> = super::scenario::look_at(eye, target);
    let t_virtual_camera = virtual_cam.inverse() * view.t_base_camera;
    let mut out = RgbImage { width: cam.width, height: cam.height, data: vec![24; (cam.width * cam.height * 3) as usize] };
    let mut depth = vec![f32::INFINITY; (cam.width * cam.height) as usize];
    for (p, rgb) in colored.xyz.iter().zip(&colored.rgb) {
        let q = t_virtual_camera * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let Some((u, v)) = cam.project([q.x, q.y, q.z], 0.05) else { continue };
        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            if let Some((x, y)) = cam.pixel_of(u + dx as f64, v + dy as f64) {
                let i = (y * cam.width + x) as usize;
                if (q.z as f32) < depth[i] {
                    depth[i] = q.z as f32;
                    out.set_pixel(x, y, *rgb);
                }
            }
        }
    }
    for t in &view.truth {
        let c = t_virtual_camera * Point3::from(t.centre_camera);
        if let Some((u, v)) = cam.project([c.x, c.y, c.z], 0.05) {
            draw_circle(&mut out, u, v, cam.fx * t.diameter / 2.0 / c.z + 2.0, mark(t));
        }
    }
    save_png(&dir.join(format!("view_{}_cloud.png", view.index)), &out)
}
