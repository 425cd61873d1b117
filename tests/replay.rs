//! `ff3d replay` end to end: the bundled bag, a bag with extreme and broken scans, a
//! truncated bag. Output bags land in the test-bag directory the interop check decodes.

mod common;

use std::process::Command;

use ff3d::bag::{BagReader, BagWriter, QosKind};
use ff3d::msgs::*;

const DEMO: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/bags/orchard_demo.mcap");

fn replay(bag: &std::path::Path, out: &std::path::Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["replay", bag.to_str().unwrap(), "--out", out.to_str().unwrap(), "--json"];
    args.extend_from_slice(extra);
    let o = Command::new(env!("CARGO_BIN_EXE_ff3d")).current_dir(env!("CARGO_MANIFEST_DIR")).args(&args).output().unwrap();
    assert!(o.status.success(), "ff3d replay: {}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// The marker arrays of `topic` in `bag`, each as (stamp, namespaces of its markers).
fn marker_arrays(bag: &std::path::Path, topic: &str) -> Vec<(Time, Vec<String>)> {
    let reader = BagReader::open(bag).unwrap();
    reader.messages(&[topic]).unwrap().map(|m| m.unwrap().decode::<MarkerArray>().unwrap()).map(|a| (a.markers[0].header.stamp, a.markers.iter().map(|k| k.ns.clone()).collect())).collect()
}

#[test]
fn the_obstacle_markers_go_out_on_their_own_topic_at_most_once_a_period() {
    // The demo bag's three scans are about 2 s apart. The fruit markers go with every map
    // update and hold no obstacle; the obstacle arrays are DELETEALL, then every Gaussian.
    let dir = common::test_bag_dir();
    let every = dir.join("obstacle_markers_1s.mcap");
    let r = replay(DEMO.as_ref(), &every, &[]);
    let gaussians = r["obstacle_gaussians"].as_u64().unwrap() as usize;
    assert!(gaussians > 1000, "{r}");
    let fruits = marker_arrays(&every, "/ff3d/markers");
    let obstacles = marker_arrays(&every, "/ff3d/obstacle_markers");
    assert_eq!((fruits.len(), obstacles.len()), (3, 3));
    assert!(fruits.iter().all(|(_, ns)| ns[0].is_empty() && ns.iter().any(|n| n == "fruits") && !ns.iter().any(|n| n == "obstacles")), "{fruits:?}");
    // Each fruit sphere has its id as a text above it.
    let last_fruits: MarkerArray = BagReader::open(&every).unwrap().messages(&["/ff3d/markers"]).unwrap().last().unwrap().unwrap().decode().unwrap();
    let spheres: Vec<&Marker> = last_fruits.markers.iter().filter(|m| m.ns == "fruits").collect();
    let ids: Vec<&Marker> = last_fruits.markers.iter().filter(|m| m.ns == "fruit_ids").collect();
    assert_eq!(spheres.len(), r["fruits"].as_u64().unwrap() as usize);
    assert_eq!(ids.len(), spheres.len());
    for (s, t) in spheres.iter().zip(&ids) {
        assert_eq!((t.id, t.r#type, t.text.clone()), (s.id, Marker::TEXT_VIEW_FACING, s.id.to_string()));
        assert!(t.pose.position.z > s.pose.position.z + 0.5 * s.scale.z);
    }
    let last = &obstacles[2].1;
    assert_eq!((last[0].as_str(), last.len()), ("", gaussians + 1), "DELETEALL, then each of the {gaussians} Gaussians");
    assert!(last[1..].iter().all(|n| n == "obstacles"));
    let first: MarkerArray = BagReader::open(&every).unwrap().messages(&["/ff3d/obstacle_markers"]).unwrap().next().unwrap().unwrap().decode().unwrap();
    assert_eq!(first.markers[0].action, Marker::DELETEALL);

    // A 3 s period: the first scan's, then the third's (over 3 s after it), not the second's.
    let slow = dir.join("obstacle_markers_3s.mcap");
    replay(DEMO.as_ref(), &slow, &["-p", "markers.obstacle_period_s:=3"]);
    let slow_stamps: Vec<Time> = marker_arrays(&slow, "/ff3d/obstacle_markers").into_iter().map(|(t, _)| t).collect();
    assert_eq!(slow_stamps, vec![obstacles[0].0, obstacles[2].0]);
    assert_eq!(marker_arrays(&slow, "/ff3d/markers").len(), 3, "the fruit markers are not throttled");
    // A 10 s period: the first scan's, and at the bag's end the last scan's, held back by it.
    let slower = dir.join("obstacle_markers_10s.mcap");
    replay(DEMO.as_ref(), &slower, &["-p", "markers.obstacle_period_s:=10"]);
    let held = marker_arrays(&slower, "/ff3d/obstacle_markers");
    assert_eq!(held.iter().map(|(t, _)| *t).collect::<Vec<_>>(), vec![obstacles[0].0, obstacles[2].0]);
    assert_eq!(held[1].1.len(), gaussians + 1, "the map the bag left");
    // Off: none at all.
    let off = dir.join("obstacle_markers_off.mcap");
    replay(DEMO.as_ref(), &off, &["-p", "markers.publish_obstacles:=false"]);
    assert!(marker_arrays(&off, "/ff3d/obstacle_markers").is_empty());
}

#[test]
fn replay_of_the_demo_bag_writes_every_output_topic_and_scores_the_map() {
    let out = common::test_bag_dir().join("replay_demo.mcap");
    let r = replay(DEMO.as_ref(), &out, &[]);
    assert_eq!(r["scans"], 3);
    assert_eq!(r["nbv_plans"], 3);
    let acc = &r["accuracy"];
    assert_eq!(acc["apples"], 9);
    assert!(acc["found"].as_u64().unwrap() >= 5, "{r}");
    let reader = BagReader::open(&out).unwrap();
    let mut counts: std::collections::HashMap<String, u64> = Default::default();
    for m in reader.messages(&[]).unwrap() {
        *counts.entry(m.unwrap().channel.topic.clone()).or_default() += 1;
    }
    for (topic, n) in [("/ff3d/detections", 3), ("/ff3d/fruits", 3), ("/ff3d/markers", 3), ("/ff3d/obstacle_markers", 3), ("/ff3d/nbv_goal", 3), ("/ff3d/nbv", 3), ("/ff3d/colored_points", 3), ("/diagnostics", 3), ("/livox/lidar", 3)] {
        assert_eq!(counts.get(topic).copied(), Some(n), "{topic} in {counts:?}");
    }
    // The NBV message carries a joint solution that holds the goal pose.
    let nbv: NextBestView = reader.messages(&["/ff3d/nbv"]).unwrap().last().unwrap().unwrap().decode().unwrap();
    let goal = ff3d::geometry::pose_to_iso(&nbv.camera_pose).unwrap();
    assert!(nbv.reachable);
    let params = ff3d::params::Params::default();
    let held = ff3d::nbv::ur5::forward(&nbv.joint_positions) * params.nbv.t_tool0_camera().unwrap();
    assert!((held.translation.vector - goal.translation.vector).norm() < 1e-6);
    assert_eq!(nbv.fruit_ids.len(), nbv.occlusion_after.len());

    // /tf from the camera poses (the demo bag has none), so a viewer places the camera-frame
    // detections in base_link: each transform is its scan's pose.
    let tfs: Vec<TFMessage> = reader.messages(&["/tf"]).unwrap().map(|m| m.unwrap().decode().unwrap()).collect();
    let poses_in: Vec<PoseStamped> = BagReader::open(DEMO).unwrap().messages(&["/camera_pose"]).unwrap().map(|m| m.unwrap().decode().unwrap()).collect();
    assert_eq!((tfs.len(), r["tf_from_camera_pose"].as_u64()), (3, Some(3)));
    for (tf, pose) in tfs.iter().zip(&poses_in) {
        let t = &tf.transforms[0];
        assert_eq!((t.header.frame_id.as_str(), t.child_frame_id.as_str(), t.header.stamp), ("base_link", params.frames.camera.as_str(), pose.header.stamp));
        let (a, b) = (ff3d::geometry::transform_to_iso(&t.transform).unwrap(), ff3d::geometry::pose_to_iso(&pose.pose).unwrap());
        assert!((a.translation.vector - b.translation.vector).norm() < 1e-12 && a.rotation.angle_to(&b.rotation) < 1e-9);
    }
    // A Detection3D's id is its map fruit's, so the same apple keeps it across scans
    // (vision_msgs: "consistency across multiple detection messages").
    let poses: Vec<PoseStamped> = reader.messages(&["/camera_pose"]).unwrap().map(|m| m.unwrap().decode().unwrap()).collect();
    let mut by_id: std::collections::HashMap<u32, Vec<nalgebra::Point3<f64>>> = Default::default();
    for m in reader.messages(&["/ff3d/detections"]).unwrap() {
        let d: Detection3DArray = m.unwrap().decode().unwrap();
        let pose = poses.iter().find(|p| p.header.stamp == d.header.stamp).expect("the scan's pose");
        let t_base_camera = ff3d::geometry::pose_to_iso(&pose.pose).unwrap();
        for det in &d.detections {
            let id: u32 = det.id.parse().unwrap_or_else(|_| panic!("id '{}' is not a map fruit's", det.id));
            let c = &det.bbox.center.position;
            by_id.entry(id).or_default().push(t_base_camera * nalgebra::Point3::new(c.x, c.y, c.z));
        }
    }
    // A fruit's last_seen is exactly the stamp of the scan that last detected it.
    let scan_stamps: Vec<Time> = reader.messages(&["/ff3d/detections"]).unwrap().map(|m| m.unwrap().decode::<Detection3DArray>().unwrap().header.stamp).collect();
    let last: FruitArray = reader.messages(&["/ff3d/fruits"]).unwrap().last().unwrap().unwrap().decode().unwrap();
    assert!(last.fruits.iter().all(|f| scan_stamps.contains(&f.last_seen)), "{:?} against {scan_stamps:?}", last.fruits.iter().map(|f| f.last_seen).collect::<Vec<_>>());
    assert!(last.fruits.iter().any(|f| f.last_seen == last.header.stamp), "fruits detected in the last scan");
    let repeated: Vec<_> = by_id.values().filter(|v| v.len() > 1).collect();
    assert!(repeated.len() >= 3, "apples detected in several scans keep their id: {by_id:?}");
    for centres in repeated {
        assert!(centres.iter().all(|c| (c - centres[0]).norm() < 0.05), "one id, one apple: {centres:?}");
    }
}

#[test]
fn extreme_and_broken_scans_are_counted_and_the_rest_processed() {
    // Not the interop directory: an 80 MB cloud is no test of a decoder.
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let common::Demo { clouds, images, poses, info, tf } = common::demo();
    let bag = dir.join("replay_extreme_in.mcap");
    let mut w = BagWriter::create(&bag).unwrap();
    let mut t = 1_760_000_000_000_000_000u64;
    w.write("/tf_static", QosKind::Latched, t, &tf).unwrap();
    w.write("/camera/color/camera_info", QosKind::SensorData, t, &info).unwrap();
    let scan = |w: &mut BagWriter, cloud: PointCloud2, image: Image, pose: PoseStamped, t: &mut u64| {
        *t += 500_000_000;
        let stamp = Time::from_nanos(*t);
        let (mut cloud, mut image, mut pose) = (cloud, image, pose);
        cloud.header.stamp = stamp;
        image.header.stamp = stamp;
        pose.header.stamp = stamp;
        w.write("/camera_pose", QosKind::SensorData, *t, &pose).unwrap();
        w.write("/camera/color/image_raw", QosKind::SensorData, *t, &image).unwrap();
        w.write("/livox/lidar", QosKind::SensorData, *t + 1, &cloud).unwrap();
    };
    let (cloud0, image0, pose0) = (clouds[0].clone(), images[0].clone(), poses[0].clone());
    // A 5-million-point cloud (the demo cloud repeated): thinned, detected.
    let mut huge = cloud0.clone();
    let reps = 5_000_000usize.div_ceil(huge.width as usize);
    huge.data = huge.data.repeat(reps);
    huge.width *= reps as u32;
    huge.row_step = huge.width * huge.point_step;
    scan(&mut w, huge, image0.clone(), pose0.clone(), &mut t);
    // Inconsistent sizes, an empty cloud, a bad quaternion, then a good scan.
    let mut short = cloud0.clone();
    short.data.truncate(1000);
    scan(&mut w, short, image0.clone(), pose0.clone(), &mut t);
    // An image in an encoding ff3d does not read, and one narrower than its CameraInfo.
    let mut yuv = image0.clone();
    yuv.encoding = "yuv422".into();
    scan(&mut w, cloud0.clone(), yuv, pose0.clone(), &mut t);
    let mut narrow = image0.clone();
    narrow.width /= 2;
    scan(&mut w, cloud0.clone(), narrow, pose0.clone(), &mut t);
    let mut empty = cloud0.clone();
    (empty.width, empty.row_step) = (0, 0);
    empty.data.clear();
    scan(&mut w, empty, image0.clone(), pose0.clone(), &mut t);
    let mut bad_pose = pose0.clone();
    bad_pose.pose.orientation.x = 3.0;
    scan(&mut w, cloud0.clone(), image0.clone(), bad_pose, &mut t);
    scan(&mut w, cloud0.clone(), image0.clone(), pose0.clone(), &mut t);
    // NaN returns (as many drivers send for no return), then the cloud 10^5 times as far: points
    // beyond the detector grid's reach, each kind counted.
    scan(&mut w, common::edit_cloud_xyz(&cloud0, |i, v| if i < 100 { f32::NAN } else { v }), image0.clone(), pose0.clone(), &mut t);
    scan(&mut w, common::edit_cloud_xyz(&cloud0, |_, v| v * 1e5), image0.clone(), pose0.clone(), &mut t);
    w.finish().unwrap();

    let out = dir.join("replay_extreme_out.mcap");
    let r = replay(&bag, &out, &["--outputs-only"]);
    assert_eq!(r["thinned_scans"], 1, "{r}");
    assert_eq!(r["non_finite_detections"], 0, "the decoder's detections are finite even for a 5-million-point cloud: {r}");
    assert_eq!(r["scans"], 6, "huge, empty, bad-pose (camera frame only), good, NaN and far: {r}");
    assert_eq!(r["non_finite_points"], 100, "{r}");
    let far = r["points_outside_detector_grid"].as_u64().unwrap();
    assert!(far > 1000, "the far cloud's coloured points: {r}");
    // Each failed scan is counted under the input at fault.
    let failed = r["failed_scans"].as_object().unwrap();
    let (w_px, h_px) = (info.width, info.height);
    let narrow_image_failure = format!("/camera/color/image_raw: image is {}x{h_px} but CameraInfo says {w_px}x{h_px}", images[0].width / 2);
    let failures = |keys: Vec<&String>| {
        let has = |prefix: &str| keys.iter().any(|k| k.starts_with(prefix));
        assert!(has("/livox/lidar: PointCloud2 data has 1000 bytes"), "{keys:?}");
        assert!(has("/camera/color/image_raw: image encoding 'yuv422' is not supported"), "{keys:?}");
        assert!(has(&narrow_image_failure), "{keys:?}");
    };
    failures(failed.keys().collect());
    let rejected = r["inputs"]["rejected"].as_object().unwrap();
    assert!(rejected.keys().any(|k| k.starts_with("/camera_pose")), "{r}");
    let per_scan: Vec<u64> = r["detections_per_scan"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
    assert_eq!(per_scan[1], 0, "the empty cloud gives no detections");
    assert!(per_scan[0] > 0 && per_scan[3] > 0 && per_scan[4] > 0, "{per_scan:?}");
    assert_eq!(per_scan[5], 0, "nothing detected 100 km away: {per_scan:?}");
    // The output's /diagnostics warn where the node's would: the far scan only.
    let diags: Vec<DiagnosticArray> = BagReader::open(&out).unwrap().messages(&["/diagnostics"]).unwrap().map(|m| m.unwrap().decode().unwrap()).collect();
    let levels: Vec<u8> = diags.iter().map(|d| d.status[0].level).collect();
    assert_eq!(levels, [0, 0, 0, 0, 0, 1], "{diags:?}");
    assert!(diags[5].status[0].message.contains("beyond the detector grid's reach"), "{:?}", diags[5]);

    // `colorize` counts the same scans, under the same inputs, and colours the rest.
    let o = Command::new(env!("CARGO_BIN_EXE_ff3d")).current_dir(env!("CARGO_MANIFEST_DIR")).args(["colorize", bag.to_str().unwrap(), "--out", dir.join("colorize_extreme_out.mcap").to_str().unwrap(), "--json"]).output().unwrap();
    assert!(o.status.success(), "ff3d colorize: {}", String::from_utf8_lossy(&o.stderr));
    let c: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!((c["clouds_colored"].as_u64(), c["non_finite_points"].as_u64()), (Some(6), Some(100)), "{c}");
    failures(c["rejected"].as_object().unwrap().keys().collect());

    // A bag cut mid-chunk: what was read is processed and the damage reported.
    let bytes = std::fs::read(DEMO).unwrap();
    let cut = dir.join("replay_truncated_in.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    // The exit status says the input was not whole (as colorize's and info's do); the report
    // and a finished output bag hold what came before the damage.
    let cut_out = dir.join("replay_truncated_out.mcap");
    let o = Command::new(env!("CARGO_BIN_EXE_ff3d")).current_dir(env!("CARGO_MANIFEST_DIR")).args(["replay", cut.to_str().unwrap(), "--out", cut_out.to_str().unwrap(), "--outputs-only", "--json"]).output().unwrap();
    assert!(!o.status.success(), "a damaged bag must not exit 0");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("input bag is damaged") && err.contains("replay_truncated_out.mcap"), "{err}");
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(r["read_error"].is_string(), "{r}");
    let scans = r["scans"].as_u64().unwrap();
    assert!(scans >= 1, "{r}");
    let detections = BagReader::open(&cut_out).unwrap().messages(&["/ff3d/detections"]).unwrap().filter(|m| m.is_ok()).count() as u64;
    assert_eq!(detections, scans, "one detection message per scan replayed before the damage");
    // `bench node` times the same scans, prints its figures and exits non-zero too.
    let o = Command::new(env!("CARGO_BIN_EXE_ff3d")).current_dir(env!("CARGO_MANIFEST_DIR")).args(["bench", "node", cut.to_str().unwrap(), "--passes", "1", "--json"]).output().unwrap();
    assert!(!o.status.success(), "bench node on a damaged bag must not exit 0");
    let b: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!((b["scans"].as_u64(), b["read_error"].is_string()), (Some(scans), true), "{b}");
    assert!(String::from_utf8_lossy(&o.stderr).contains("the bag is damaged"));

    // A weight file that is not one: a clear error naming the file, before any output.
    let o = Command::new(env!("CARGO_BIN_EXE_ff3d")).current_dir(env!("CARGO_MANIFEST_DIR")).args(["replay", DEMO, "--out", dir.join("x.mcap").to_str().unwrap(), "-p", "detect.weights:=bags/colorize_demo.mcap"]).output().unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("detect.weights 'bags/colorize_demo.mcap'"), "{err}");
}

#[test]
fn scans_from_one_pose_are_detected_together_with_accumulate_scans() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let common::Demo { clouds, images, poses, info, tf } = common::demo();
    // Scans by the demo's view: A A A B C (C), each a new stamp; A's three the same cloud.
    let write = |name: &str, views: &[usize]| {
        let bag = dir.join(name);
        let mut w = BagWriter::create(&bag).unwrap();
        let mut t = 1_760_000_000_000_000_000u64;
        w.write("/tf_static", QosKind::Latched, t, &tf).unwrap();
        w.write("/camera/color/camera_info", QosKind::SensorData, t, &info).unwrap();
        let mut stamps = Vec::new();
        for v in views {
            t += 500_000_000;
            let stamp = Time::from_nanos(t);
            let (mut cloud, mut image, mut pose) = (clouds[*v].clone(), images[*v].clone(), poses[*v].clone());
            (cloud.header.stamp, image.header.stamp, pose.header.stamp) = (stamp, stamp, stamp);
            w.write("/camera_pose", QosKind::SensorData, t, &pose).unwrap();
            w.write("/camera/color/image_raw", QosKind::SensorData, t, &image).unwrap();
            w.write("/livox/lidar", QosKind::SensorData, t + 1, &cloud).unwrap();
            stamps.push(stamp);
        }
        w.finish().unwrap();
        (bag, stamps)
    };
    let detections = |out: &std::path::Path| -> Vec<Detection3DArray> { BagReader::open(out).unwrap().messages(&["/ff3d/detections"]).unwrap().map(|m| m.unwrap().decode().unwrap()).collect() };
    // Without the sphere fits a window of one cloud twice detects as the cloud alone: the
    // detector's voxels take the mean colour, so the merged copy changes nothing.
    let plain = ["-p", "refine.enabled:=false", "--outputs-only"];
    let (bag, stamps) = write("accumulate_in.mcap", &[0, 0, 0, 1, 2, 2]);
    let out = dir.join("accumulate_out.mcap");
    let r = replay(&bag, &out, &[&plain[..], &["-p", "detect.accumulate_scans:=2"]].concat());
    assert_eq!((r["scans"].as_u64(), r["detector_runs"].as_u64(), r["scans_in_last_window"].as_u64()), (Some(6), Some(4), Some(0)), "{r}");
    let windows = detections(&out);
    // A A | A (closed by B) | B (closed by C) | C C
    let window_stamps: Vec<Time> = windows.iter().map(|d| d.header.stamp).collect();
    assert_eq!(window_stamps, vec![stamps[1], stamps[2], stamps[3], stamps[5]]);
    let (single, _) = write("accumulate_single_in.mcap", &[0, 1, 2]);
    let single_out = dir.join("accumulate_single_out.mcap");
    replay(&single, &single_out, &plain);
    let alone = detections(&single_out);
    for (merged, one) in [(&windows[0], &alone[0]), (&windows[1], &alone[0]), (&windows[2], &alone[1]), (&windows[3], &alone[2])] {
        assert_eq!(merged.detections.len(), one.detections.len());
        assert!(!one.detections.is_empty());
        for (a, b) in merged.detections.iter().zip(&one.detections) {
            let (pa, pb) = (&a.bbox.center.position, &b.bbox.center.position);
            assert!((pa.x - pb.x).abs() < 1e-4 && (pa.y - pb.y).abs() < 1e-4 && (pa.z - pb.z).abs() < 1e-4, "{a:?} vs {b:?}");
            assert!((a.results[0].hypothesis.score - b.results[0].hypothesis.score).abs() < 1e-4);
        }
    }
    let counts = |out: &std::path::Path, topic: &str| BagReader::open(out).unwrap().messages(&[topic]).unwrap().count();
    assert_eq!((counts(&out, "/ff3d/colored_points"), counts(&out, "/ff3d/fruits")), (6, 4), "a coloured cloud per scan, a map per window");
    // A bag that ends mid-window: the last window is detected at the end, and said so.
    let (bag, _) = write("accumulate_end_in.mcap", &[0, 0, 0]);
    let r = replay(&bag, &dir.join("accumulate_end_out.mcap"), &[&plain[..], &["-p", "detect.accumulate_scans:=2"]].concat());
    assert_eq!((r["detector_runs"].as_u64(), r["scans_in_last_window"].as_u64()), (Some(2), Some(1)), "{r}");
    assert_eq!(r["detections_per_scan"].as_array().unwrap().len(), 2);
    // Scans 0.5 s apart with `detect.window_timeout_s` 0.4: each comes too late to join the
    // one before, as when the node detected the window in the pause between them.
    let r = replay(&bag, &dir.join("accumulate_gap_out.mcap"), &[&plain[..], &["-p", "detect.accumulate_scans:=2", "-p", "detect.window_timeout_s:=0.4"]].concat());
    assert_eq!((r["detector_runs"].as_u64(), r["scans_in_last_window"].as_u64()), (Some(3), Some(1)), "{r}");
}

/// Each image and pose stamped 10 ms before its cloud: a cloud is matched for certain only once
/// a message stamped after it arrives, so the last scan is complete only at the bag's end,
/// where replay and bench node both flush the synchronizer.
#[test]
fn a_scan_completed_only_at_the_bags_end_is_processed_and_timed() {
    let dir = common::scratch_dir("cloud_first");
    let common::Demo { clouds, images, poses, info, tf } = common::demo();
    let bag = dir.join("cloud_first.mcap");
    let mut w = BagWriter::create(&bag).unwrap();
    let t0 = 1_760_000_000_000_000_000u64;
    w.write("/tf_static", QosKind::Latched, t0, &tf).unwrap();
    w.write("/camera/color/camera_info", QosKind::SensorData, t0, &info).unwrap();
    for (i, ((cloud, image), pose)) in clouds.iter().zip(&images).zip(&poses).enumerate() {
        let t = t0 + (i as u64 + 1) * 2_000_000_000;
        let stamp = Time::from_nanos(t);
        let (mut cloud, mut image, mut pose) = (cloud.clone(), image.clone(), pose.clone());
        let before = Time::from_nanos(t - 10_000_000);
        (cloud.header.stamp, image.header.stamp, pose.header.stamp) = (stamp, before, before);
        w.write("/camera/color/image_raw", QosKind::SensorData, t - 10_000_000, &image).unwrap();
        w.write("/camera_pose", QosKind::SensorData, t - 10_000_000, &pose).unwrap();
        w.write("/livox/lidar", QosKind::SensorData, t, &cloud).unwrap();
    }
    w.finish().unwrap();
    let fast = ["-p", "detect.grid_shifts:=1", "-p", "refine.enabled:=false"];
    let r = replay(&bag, &dir.join("cloud_first_out.mcap"), &[&["--outputs-only"][..], &fast].concat());
    let o = Command::new(env!("CARGO_BIN_EXE_ff3d")).current_dir(env!("CARGO_MANIFEST_DIR")).args(["bench", "node", bag.to_str().unwrap(), "--passes", "1", "--json"]).args(fast).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let bench: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!((r["scans"].as_u64(), bench["scans"].as_u64()), (Some(3), Some(3)), "replay {r}\nbench {bench}");
    assert_eq!((bench["failed_scans"].as_object().map(|f| f.len()), bench["sync"]["matched"].as_u64()), (Some(0), Some(3)), "{bench}");
    // Which executor was timed, and how many passes, as replay reports its executor.
    assert_eq!(bench["passes"], 1, "{bench}");
    assert_eq!(bench["executor"], r["executor"], "{bench}");
    assert!(bench["executor"].as_str().unwrap().starts_with("detector executor: "), "{bench}");
}

#[test]
fn replaying_a_bag_with_an_earlier_runs_outputs_keeps_them_apart() {
    // A bag recorded on the robot with `ros2 bag record -a` holds the node's outputs too:
    // replayed, they go under /recorded and this run's outputs onto the topics themselves.
    let first = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("replay_first_pass.mcap");
    let r1 = replay(DEMO.as_ref(), &first, &[]);
    assert_eq!(r1["recorded_outputs"], 0, "{r1}");
    let out = common::test_bag_dir().join("replay_of_a_replay.mcap");
    let r2 = replay(&first, &out, &[]);
    let own = ["/ff3d/detections", "/ff3d/colored_points", "/ff3d/fruits", "/ff3d/markers", "/ff3d/obstacle_markers", "/ff3d/nbv_goal", "/ff3d/nbv"];
    assert_eq!(r2["recorded_outputs"], 3 * own.len() as u64, "{r2}");
    assert_eq!(r2["scans"], 3);
    let reader = BagReader::open(&out).unwrap();
    let mut counts: std::collections::HashMap<String, u64> = Default::default();
    for m in reader.messages(&[]).unwrap() {
        *counts.entry(m.unwrap().channel.topic.clone()).or_default() += 1;
    }
    for topic in own {
        assert_eq!(counts.get(topic).copied(), Some(3), "{topic} in {counts:?}");
        assert_eq!(counts.get(&format!("/recorded{topic}")).copied(), Some(3), "/recorded{topic} in {counts:?}");
    }
    assert_eq!(counts.get("/diagnostics").copied(), Some(6), "/diagnostics is shared: the earlier run's 3 and this run's 3");
    // The first run wrote /tf from the camera poses (the demo bag has none); this input has it,
    // so it is copied, not written again.
    assert_eq!((r1["tf_from_camera_pose"].as_u64(), r2["tf_from_camera_pose"].as_u64(), counts.get("/tf").copied()), (Some(3), Some(0), Some(3)), "{r2}");
    // The same pipeline on the same inputs: this run's detections are the recorded ones.
    let detections = |topic: &str| -> Vec<Detection3DArray> { reader.messages(&[topic]).unwrap().map(|m| m.unwrap().decode().unwrap()).collect() };
    assert_eq!(detections("/ff3d/detections"), detections("/recorded/ff3d/detections"));
    // Once more: what was under /recorded moves one level down, so no two runs share a topic.
    let third = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("replay_third_pass.mcap");
    let r3 = replay(&out, &third, &[]);
    assert_eq!(r3["recorded_outputs"], 2 * 3 * own.len() as u64, "{r3}");
    let reader = BagReader::open(&third).unwrap();
    let mut counts: std::collections::HashMap<String, u64> = Default::default();
    for m in reader.messages(&[]).unwrap() {
        *counts.entry(m.unwrap().channel.topic.clone()).or_default() += 1;
    }
    for topic in own {
        for prefix in ["", "/recorded", "/recorded/recorded"] {
            assert_eq!(counts.get(&format!("{prefix}{topic}")).copied(), Some(3), "{prefix}{topic} in {counts:?}");
        }
    }
}

/// What a running node does with `ros2 param set` (`Perception::set_params`): a parameter the
/// pipeline reads at each scan applies from the next one and the map is kept; a start-only
/// parameter, or a value invalid with the others, is refused by name and nothing changes.
#[test]
fn new_parameters_apply_from_the_next_scan_and_keep_the_map() {
    use ff3d::node::core::Perception;
    let d = common::demo();
    let mut params = ff3d::params::Params::default();
    params.detect.grid_shifts = 1;
    params.refine.enabled = false;
    let scans = common::demo_scans(&d, &params, 3);
    let mut perception = Perception::new(&params).unwrap();
    assert!(!perception.process(&scans[0]).unwrap().detections.is_empty());
    let fruits = perception.fruit_ids();
    assert!(!fruits.is_empty());

    let mut start_only = params.clone();
    start_only.detect.score_threshold = 0.99;
    start_only.topics.lidar = "/other/points".into();
    let e = perception.set_params(&start_only).unwrap_err().to_string();
    assert!(e.contains("topics.lidar") && e.contains("read at start"), "{e}");
    let mut invalid = params.clone();
    invalid.nbv.reach_min_m = 2.0;
    assert!(perception.set_params(&invalid).unwrap_err().to_string().contains("nbv.reach_min_m"));
    assert_eq!(perception.params, params, "a refused set changed the parameters");

    let mut strict = params.clone();
    strict.detect.score_threshold = 0.99;
    perception.set_params(&strict).unwrap();
    let out = perception.process(&scans[1]).unwrap();
    assert!(out.detections.is_empty(), "{} detections above a 0.99 threshold", out.detections.len());
    perception.set_params(&params).unwrap();
    assert!(!perception.process(&scans[2]).unwrap().detections.is_empty());
    let kept = perception.fruit_ids();
    assert!(fruits.iter().all(|id| kept.contains(id)), "the first scan's fruits {fruits:?} are not all in the map after the third: {kept:?}");

    // With the sphere fits on, fitted fruits hold their fit; turned off, every fruit is back at
    // its detections' estimate (a fit would otherwise be held forever, never refitted).
    let mut fitting = params.clone();
    fitting.refine.enabled = true;
    perception.set_params(&fitting).unwrap();
    perception.process(&scans[0]).unwrap();
    assert!(perception.world.map.fruits.iter().any(|f| f.sphere_fit), "no fruit fitted with refine.enabled");
    perception.set_params(&params).unwrap();
    assert!(perception.world.map.fruits.iter().all(|f| !f.sphere_fit && f.center == f.detected_center && f.diameter == f.detected_diameter));

    // A crop box set while running takes out of the map what it would have kept out of it:
    // the fruits mapped before outside it go, the planner's with them; the rest stay.
    let centres: Vec<(u32, [f64; 3])> = perception.world.map.fruits.iter().map(|f| (f.id, f.center)).collect();
    let (lo, hi) = centres.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (_, c)| (lo.min(c[1]), hi.max(c[1])));
    let cut = (lo + hi) / 2.0;
    let mut cropped = params.clone();
    cropped.apply_overrides(&[format!("map.crop_box_m:=[-10, -10, -10, 10, {cut}, 10]").as_str()]).unwrap();
    let applied = perception.set_params(&cropped).unwrap();
    let outside: Vec<u32> = centres.iter().filter(|(_, c)| c[1] > cut).map(|(id, _)| *id).collect();
    assert!(!outside.is_empty() && outside.len() < centres.len(), "{centres:?}");
    assert_eq!(applied.fruits_outside_crop_box, outside);
    assert_eq!(perception.world.map.len(), centres.len() - outside.len());
    assert!(perception.world.planner_fruits().iter().all(|f| !outside.contains(&f.id)));
    assert!(perception.set_params(&cropped).unwrap().fruits_outside_crop_box.is_empty(), "the same box again removes nothing");
}

/// The demo bag with its images as image_transport's compressed plugin sends PNG (lossless),
/// on `/camera/color/image_raw/compressed`; everything else as recorded.
fn demo_with_png_images(path: &std::path::Path) {
    let reader = BagReader::open(DEMO).unwrap();
    let mut w = BagWriter::create(path).unwrap();
    for m in reader.messages(&[]).unwrap() {
        let m = m.unwrap();
        if m.channel.topic != "/camera/color/image_raw" {
            w.copy(&m).unwrap();
            continue;
        }
        let png = common::png_compressed(&m.decode().unwrap());
        w.write("/camera/color/image_raw/compressed", QosKind::SensorData, m.log_time_ns, &png).unwrap();
    }
    w.finish().unwrap();
}

/// `topics.image_transport: compressed` reads the images as image_transport's compressed
/// transport carries them: lossless PNG gives the raw images' outputs exactly. Left at raw on
/// such a bag, replay makes no scan and says what to set.
#[test]
fn compressed_images_replay_as_the_raw_ones() {
    let bag = common::test_bag_dir().join("demo_png_images.mcap");
    demo_with_png_images(&bag);
    let fast = ["-p", "detect.grid_shifts:=1"];
    let dir = common::scratch_dir("compressed_images");
    let raw_out = dir.join("raw.mcap");
    let png_out = common::test_bag_dir().join("replay_png_images.mcap");
    let raw = replay(DEMO.as_ref(), &raw_out, &fast);
    let png = replay(&bag, &png_out, &[fast[0], fast[1], "-p", "topics.image_transport:=compressed"]);
    assert_eq!(png["scans"], 3, "{png}");
    for key in ["detections", "detections_per_scan", "fruits", "accuracy", "inputs"] {
        assert_eq!(png[key], raw[key], "{key}");
    }
    let detections = |out: &std::path::Path| -> Vec<Vec<u8>> { BagReader::open(out).unwrap().messages(&["/ff3d/detections"]).unwrap().map(|m| m.unwrap().data.clone()).collect() };
    assert_eq!(detections(&png_out), detections(&raw_out));
    assert!(png.get("image_transport_hint").is_none());

    let unset = replay(&bag, &dir.join("unset.mcap"), &fast);
    assert_eq!(unset["scans"], 0);
    let hint = unset["image_transport_hint"].as_str().expect("a hint");
    assert!(hint.contains("/camera/color/image_raw/compressed") && hint.contains("-p topics.image_transport:=compressed"), "{hint}");
    // `ff3d colorize` and `ff3d bench node` say the same.
    let o = Command::new(env!("CARGO_BIN_EXE_ff3d")).current_dir(env!("CARGO_MANIFEST_DIR")).args(["colorize", bag.to_str().unwrap(), "--out", dir.join("colored.mcap").to_str().unwrap(), "--json"]).output().unwrap();
    let colorized: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!((colorized["clouds_colored"].as_u64(), colorized["image_transport_hint"].as_str()), (Some(0), Some(hint)));
    let o = Command::new(env!("CARGO_BIN_EXE_ff3d")).current_dir(env!("CARGO_MANIFEST_DIR")).args(["bench", "node", bag.to_str().unwrap(), "--passes", "1"]).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains(hint), "{}", String::from_utf8_lossy(&o.stderr));
}

/// `detect.accumulate_scans` lowered to 1 while a window is open: the scan that closes it
/// would also fill its own window; each window's detections get an output of their own (the
/// second waits for the next scan or the flush), none overwritten.
#[test]
fn a_window_filled_right_after_one_closed_keeps_both_outputs() {
    use ff3d::node::core::Perception;
    let d = common::demo();
    let mut params = ff3d::params::Params::default();
    params.detect.grid_shifts = 1;
    params.refine.enabled = false;
    params.detect.accumulate_scans = 3;
    let scans = common::demo_scans(&d, &params, 2);
    // Each scan detected alone, for reference.
    let mut single = params.clone();
    single.detect.accumulate_scans = 1;
    let alone: Vec<usize> = scans.iter().map(|s| Perception::new(&single).unwrap().process(s).unwrap().detections.len()).collect();
    assert!(alone.iter().all(|&n| n > 0));

    let mut perception = Perception::new(&params).unwrap();
    assert_eq!(perception.process(&scans[0]).unwrap().detected_scans, 0);
    perception.set_params(&single).unwrap();
    let closed = perception.process(&scans[1]).unwrap();
    assert_eq!((closed.detected_scans, closed.detections.len(), closed.detections_stamp), (1, alone[0], scans[0].cloud.header.stamp));
    assert_eq!(perception.scans_awaiting_detection(), 1, "the second scan's window was detected into the same output");
    let held = perception.flush().unwrap().unwrap();
    assert_eq!((held.detected_scans, held.detections.len(), held.detections_stamp), (1, alone[1], scans[1].cloud.header.stamp));
}

/// A params file with relative input topic names under a namespace (`node.namespace: /left`,
/// `topics.lidar: livox/lidar`) reads the topics the node subscribes with it
/// (`/left/livox/lidar`): replay, colorize and bench node find the demo's scans on a bag
/// recorded under `/left`, replay's outputs are the plain bag's, and a message that does not
/// decode is counted under its full name.
#[test]
fn relative_topic_names_are_read_under_the_namespace_as_the_node_subscribes_them() {
    let dir = common::scratch_dir("relative_topics");
    let params_file = dir.join("left.yaml");
    std::fs::write(
        &params_file,
        "ff3d:\n  ros__parameters:\n    node:\n      namespace: /left\n    detect:\n      grid_shifts: 1\n    topics:\n      lidar: livox/lidar\n      image: camera/color/image_raw\n      camera_info: camera/color/camera_info\n      camera_pose: camera_pose\n      tf_static: tf_static\n      ground_truth: ff3d/ground_truth\n",
    )
    .unwrap();
    let (clean, broken) = (dir.join("left.mcap"), dir.join("left_broken.mcap"));
    for (path, garbage) in [(&clean, false), (&broken, true)] {
        let mut w = BagWriter::create(path).unwrap();
        for m in BagReader::open(DEMO).unwrap().messages(&[]).unwrap() {
            let m = m.unwrap();
            let topic = format!("/left{}", m.channel.topic);
            w.copy_as(&m, &topic).unwrap();
            if garbage && m.channel.topic == "/tf_static" {
                let ch = &m.channel;
                let id = w.add_topic(&topic, &ch.type_name, &ch.definition, "").unwrap();
                w.write_raw(id, m.log_time_ns, m.log_time_ns, &[0, 1, 0, 0, 9]).unwrap();
            }
        }
        w.finish().unwrap();
    }
    let with_file = ["--params-file", params_file.to_str().unwrap()];
    let plain = replay(DEMO.as_ref(), &dir.join("plain_out.mcap"), &["-p", "detect.grid_shifts:=1"]);
    let out = dir.join("left_out.mcap");
    let left = replay(&broken, &out, &with_file);
    assert_eq!(left["scans"], 3, "{left}");
    for key in ["detections", "detections_per_scan", "fruits", "accuracy"] {
        assert_eq!(left[key], plain[key], "{key}");
    }
    let rejected = left["inputs"]["rejected"].as_object().unwrap();
    assert!(rejected.len() == 1 && rejected.keys().all(|k| k.starts_with("/left/tf_static: ")), "{rejected:?}");
    // `~/` outputs are the node's under its namespace.
    let reader = BagReader::open(&out).unwrap();
    assert_eq!(reader.messages(&["/left/ff3d/detections"]).unwrap().count(), 3);

    let run = |args: &[&str]| Command::new(env!("CARGO_BIN_EXE_ff3d")).current_dir(env!("CARGO_MANIFEST_DIR")).args(args).args(with_file).output().unwrap();
    let o = run(&["colorize", clean.to_str().unwrap(), "--out", dir.join("colored.mcap").to_str().unwrap(), "--json"]);
    let colorized: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(colorized["clouds_colored"], 3, "{colorized}");
    // bench node times the broken bag's scans and counts the message that does not decode.
    let o = run(&["bench", "node", broken.to_str().unwrap(), "--passes", "1", "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let bench: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(bench["scans"], 3, "{bench}");
    let rejected = bench["rejected_inputs"].as_object().unwrap();
    assert!(rejected.len() == 1 && rejected.iter().all(|(k, n)| k.starts_with("/left/tf_static: ") && n == 1), "{bench}");
    assert_eq!(bench["failed_scans"].as_object().map(|f| f.len()), Some(0), "{bench}");

    // Without the file no scan is made, and each command names the inputs it lacks and the
    // bag's topics of their types.
    let unset = replay(&clean, &dir.join("unset.mcap"), &[]);
    assert_eq!(unset["scans"], 0);
    let missing: Vec<&str> = unset["missing_inputs"].as_array().expect("missing inputs").iter().map(|m| m.as_str().unwrap()).collect();
    assert_eq!(missing.len(), 3, "{missing:?}");
    assert_eq!(missing[0], "the bag has no /livox/lidar (topics.lidar); its sensor_msgs/msg/PointCloud2 topics: /left/livox/lidar");
    assert!(missing[1].starts_with("the bag has no /camera/color/image_raw (topics.image); its sensor_msgs/msg/Image topics: /left/camera/color/image_raw"), "{missing:?}");
    let o = Command::new(env!("CARGO_BIN_EXE_ff3d")).current_dir(env!("CARGO_MANIFEST_DIR")).args(["colorize", clean.to_str().unwrap(), "--out", dir.join("unset_colored.mcap").to_str().unwrap(), "--json"]).output().unwrap();
    let colorized: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(colorized["missing_inputs"], unset["missing_inputs"]);
    let o = Command::new(env!("CARGO_BIN_EXE_ff3d")).current_dir(env!("CARGO_MANIFEST_DIR")).args(["bench", "node", clean.to_str().unwrap(), "--passes", "1"]).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains(missing[0]), "{}", String::from_utf8_lossy(&o.stderr));
}

/// The node's `/diagnostics` status judges each period: WARN, naming what grew, for a period
/// in which something was rejected or failed; OK again once a period passes clean (one scan
/// skipped at start-up, before CameraInfo, must not leave the node WARN for good).
#[test]
fn the_nodes_diagnostics_warn_for_the_period_that_had_a_problem_only() {
    use ff3d::node::ros::WarnCounts;
    let start = WarnCounts::default();
    let (level, message) = start.status_since(&start);
    assert_eq!((level, message.as_str()), (DiagnosticStatus::OK, "running"));
    let skipped = WarnCounts { malformed: 1, ..start };
    let (level, message) = skipped.status_since(&start);
    assert_eq!(level, DiagnosticStatus::WARN);
    assert!(message.contains("1 input message(s) rejected") && !message.contains("failed"), "{message}");
    assert_eq!(skipped.status_since(&skipped).0, DiagnosticStatus::OK, "a clean period after it");
    let worse = WarnCounts { malformed: 4, scans_failed: 2, points_outside_detector_grid: 7, ..skipped };
    let (level, message) = worse.status_since(&skipped);
    assert_eq!(level, DiagnosticStatus::WARN);
    assert!(message.contains("3 input message(s) rejected") && message.contains("2 scan(s) failed") && message.contains("7 point(s) beyond"), "{message}");
    for one in [WarnCounts { parameter_requests_failed: 1, ..start }, WarnCounts { detections_non_finite: 1, ..start }] {
        assert_eq!(one.status_since(&start).0, DiagnosticStatus::WARN, "{one:?}");
    }
}
