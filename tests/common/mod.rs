//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

pub fn rng(seed: u64) -> StdRng {
    StdRng::seed_from_u64(seed)
}

/// Where tests leave the bags they write, for the interop check in `.ci/run`.
pub fn test_bag_dir() -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("test-bags");
    std::fs::create_dir_all(&dir).expect("create test-bags dir");
    dir
}

pub fn scratch_dir(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

pub fn random_bytes(rng: &mut StdRng, max_len: usize) -> Vec<u8> {
    let len = rng.random_range(0..=max_len);
    (0..len).map(|_| rng.random()).collect()
}

/// Byte-level mutations of a valid input: flips, overwrites with extreme values, truncation,
/// insertion.
pub fn mutate(rng: &mut StdRng, input: &[u8]) -> Vec<u8> {
    let mut v = input.to_vec();
    for _ in 0..rng.random_range(1..=4) {
        if v.is_empty() {
            v.push(rng.random());
            continue;
        }
        let i = rng.random_range(0..v.len());
        match rng.random_range(0..5) {
            0 => v[i] ^= 1 << rng.random_range(0..8),
            1 => v[i] = 0xff,
            2 => {
                let end = (i + 4).min(v.len());
                v[i..end].fill(0xff);
            }
            3 => v.truncate(i),
            _ => v.insert(i, rng.random()),
        }
    }
    v
}

/// The simulator at half resolution (640x360, same field of view) with `lidar_points` rays:
/// fast enough for tests.
pub fn small_sim_config(lidar_points: usize) -> ff3d::sim::scenario::SimConfig {
    let mut c = ff3d::sim::scenario::SimConfig::default();
    c.camera.width = 640;
    c.camera.height = 360;
    c.camera.fx = 455.0;
    c.camera.fy = 455.0;
    c.lidar.points = lidar_points;
    c
}

/// The bundled demo bag's messages, decoded, by topic.
pub struct Demo {
    pub clouds: Vec<ff3d::msgs::PointCloud2>,
    pub images: Vec<ff3d::msgs::Image>,
    pub poses: Vec<ff3d::msgs::PoseStamped>,
    pub info: ff3d::msgs::CameraInfo,
    pub tf: ff3d::msgs::TFMessage,
}

pub fn demo() -> Demo {
    let r = ff3d::bag::BagReader::open(concat!(env!("CARGO_MANIFEST_DIR"), "/bags/orchard_demo.mcap")).unwrap();
    let mut d = Demo { clouds: vec![], images: vec![], poses: vec![], info: Default::default(), tf: Default::default() };
    for m in r.messages(&[]).unwrap() {
        let m = m.unwrap();
        match m.channel.topic.as_str() {
            "/livox/lidar" => d.clouds.push(m.decode().unwrap()),
            "/camera/color/image_raw" => d.images.push(m.decode().unwrap()),
            "/camera_pose" => d.poses.push(m.decode().unwrap()),
            "/camera/color/camera_info" => d.info = m.decode().unwrap(),
            "/tf_static" => d.tf = m.decode().unwrap(),
            _ => {}
        }
    }
    d
}

/// The demo's first `views` scans, synchronized by the pipeline's input stage with `params`.
pub fn demo_scans(d: &Demo, params: &ff3d::params::Params, views: usize) -> Vec<ff3d::node::core::ScanInput> {
    use ff3d::node::core::{Input, InputStage};
    let mut inputs = InputStage::new(params).unwrap();
    let mut scans = inputs.push(Input::CameraInfo(d.info.clone()));
    scans.extend(inputs.push(Input::TfStatic(d.tf.clone())));
    for i in 0..views {
        scans.extend(inputs.push(Input::Pose(d.poses[i].clone())));
        scans.extend(inputs.push(Input::Image(d.images[i].clone())));
        scans.extend(inputs.push(Input::Cloud(d.clouds[i].clone())));
    }
    scans.extend(inputs.flush());
    assert_eq!(scans.len(), views, "the demo's scans");
    scans
}

/// The cloud with each x, y and z (float32, little-endian, one row) replaced by
/// `edit(point index, value)`.
pub fn edit_cloud_xyz(cloud: &ff3d::msgs::PointCloud2, edit: impl Fn(usize, f32) -> f32) -> ff3d::msgs::PointCloud2 {
    let mut c = cloud.clone();
    assert_eq!(c.height, 1, "one row");
    let offsets: Vec<usize> = ["x", "y", "z"].iter().map(|n| c.fields.iter().find(|f| f.name == *n).expect("an xyz cloud").offset as usize).collect();
    for i in 0..c.width as usize {
        for &o in &offsets {
            let at = i * c.point_step as usize + o;
            let v = f32::from_le_bytes(c.data[at..at + 4].try_into().expect("4 bytes"));
            c.data[at..at + 4].copy_from_slice(&edit(i, v).to_le_bytes());
        }
    }
    c
}

/// `image` as image_transport's compressed plugin sends it in PNG (lossless): format
/// `rgb8; png compressed bgr8`, the same header. PNG written by the `image` crate's encoder.
pub fn png_compressed(image: &ff3d::msgs::Image) -> ff3d::msgs::CompressedImage {
    let rgb = ff3d::sensor::image::decode_image(image).expect("a raw image");
    let mut data = Vec::new();
    image::ImageEncoder::write_image(image::codecs::png::PngEncoder::new(&mut data), &rgb.data, rgb.width, rgb.height, image::ExtendedColorType::Rgb8).expect("PNG encoding");
    ff3d::msgs::CompressedImage { header: image.header.clone(), format: "rgb8; png compressed bgr8".into(), data }
}
