//! The simulator's ground truth checked independently of how it was computed.

mod common;

use ff3d::params::Params;
use ff3d::sim::output::{colorize_view, write_bag};
use ff3d::sim::scenario::{Session, SimConfig};
use ff3d::sim::sensors::{pixel_ray, NO_PRIMITIVE};
use ff3d::sim::world::Kind;
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};

fn small_config() -> SimConfig {
    common::small_sim_config(30_000)
}

#[test]
fn same_seed_same_bag_bytes_other_seed_other_bytes() {
    let dir = common::test_bag_dir();
    let config = small_config();
    let params = Params::default();
    let write = |seed: u64, name: &str| {
        let s = Session::new(&config, seed).unwrap();
        let views = s.run_scan_path(2, |_| {}).unwrap();
        let p = dir.join(name);
        write_bag(&s, &views, &params, &p).unwrap();
        std::fs::read(p).unwrap()
    };
    let a = write(3, "sim_seed3_a.mcap");
    let b = write(3, "sim_seed3_b.mcap");
    let c = write(4, "sim_seed4.mcap");
    assert_eq!(a, b, "same seed must give the same bytes");
    assert_ne!(a, c);
}

#[test]
fn lidar_points_on_apples_lie_on_their_spheres() {
    let mut config = small_config();
    config.lidar.range_noise_m = 0.0;
    let s = Session::new(&config, 11).unwrap();
    let views = s.run_scan_path(1, |_| {}).unwrap();
    let v = &views[0];
    let t_base_lidar = v.t_base_camera * s.t_camera_lidar_true;
    let mut checked = 0;
    for (p, prim) in v.lidar.points.iter().zip(&v.lidar.primitive) {
        let Some(prim) = prim else { continue };
        if let Kind::Apple(i) = s.scene.world.primitives[*prim as usize].kind {
            let a = &s.scene.apples[i as usize];
            let q = t_base_lidar * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let err = ((q - a.centre).norm() - a.radius).abs();
            assert!(err < 2e-4, "apple {i}: point {err} m off its sphere");
            checked += 1;
        }
    }
    assert!(checked > 200, "only {checked} apple points");
    // With noise, the points scatter about the sphere with about the configured sigma.
    let s = Session::new(&small_config(), 11).unwrap();
    let v = &s.run_scan_path(1, |_| {}).unwrap()[0];
    let t_base_lidar = v.t_base_camera * s.t_camera_lidar_true;
    let errs: Vec<f64> = v.lidar.points.iter().zip(&v.lidar.primitive).filter_map(|(p, prim)| {
        let Kind::Apple(i) = s.scene.world.primitives[(*prim)? as usize].kind else { return None };
        let a = &s.scene.apples[i as usize];
        Some((t_base_lidar * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64) - a.centre).norm() - a.radius)
    }).collect();
    let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
    assert!(rms > 0.01 && rms < 0.03, "rms {rms} for sigma 0.02 along the ray");
}

#[test]
fn lidar_only_apple_counts_match_the_views_truth_and_coverage_grows_with_views() {
    let s = Session::new(&small_config(), 11).unwrap();
    let views = s.run_scan_path(3, |_| {}).unwrap();
    let mut on_apples = 0;
    for v in &views {
        let counts = s.lidar_apple_points(v.index, v.joints).unwrap();
        let truth: Vec<u32> = v.truth.iter().map(|t| t.lidar_points).collect();
        assert_eq!(counts, truth, "view {}", v.index);
        on_apples += counts.iter().sum::<u32>();
    }
    assert!(on_apples > 100, "only {on_apples} returns on apples");
    // More sampled views never see less: the first views of a longer sample are the same.
    let nbv = ff3d::params::Params::default().nbv.to_nbv().unwrap();
    let few = ff3d::trial::coverage(1, 11, &small_config(), &nbv, 4, 3).unwrap();
    let many = ff3d::trial::coverage(1, 11, &small_config(), &nbv, 16, 3).unwrap();
    assert_eq!((few.apples, many.apples), (s.scene.apples.len(), s.scene.apples.len()));
    assert!(few.views_reached > 0 && few.views_reached <= 4 && many.views_reached >= few.views_reached);
    assert!(few.max_points.iter().zip(&many.max_points).all(|(a, b)| a <= b), "{:?} against {:?}", few.max_points, many.max_points);
    assert!(many.seeable >= few.seeable && many.seeable > 0);
    assert_eq!(many.seeable, many.max_points.iter().filter(|n| **n >= ff3d::train::trainer::MIN_EVAL_POINTS).count());
    let none = ff3d::trial::coverage(1, 11, &small_config(), &nbv, 0, 3).unwrap();
    assert_eq!((none.views_reached, none.seeable), (0, 0));
    // With nothing sampled, the views are the initial one alone; more views add apples.
    let initial = s.reach(&s.scan_path(1)[0], &ff3d::nbv::ur5::HOME).unwrap();
    let by_initial = s.lidar_apple_points(0, initial).unwrap().iter().filter(|n| **n >= ff3d::train::trainer::MIN_EVAL_POINTS).count();
    assert_eq!(none.seeable_in_views, by_initial);
    assert!(many.seeable_in_views >= by_initial && many.seeable_in_views <= many.apples);
}

#[test]
fn occlusion_ratio_agrees_with_rays_to_silhouette_samples() {
    let s = Session::new(&small_config(), 5).unwrap();
    let views = s.run_scan_path(2, |_| {}).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(9);
    let mut compared = 0;
    let mut worst: f64 = 0.0;
    for v in &views {
        let origin = Point3::from(v.t_base_camera.translation.vector);
        for t in &v.truth {
            let c = Vector3::from(t.centre_camera);
            let r = t.diameter / 2.0;
            // Only apples wholly inside the image and large enough to count pixels on.
            let inside = [[-1.0, -1.0], [1.0, 1.0], [-1.0, 1.0], [1.0, -1.0]].iter().all(|[dx, dy]| {
                s.camera.project([c.x + dx * r, c.y + dy * r, c.z], 0.05).and_then(|(u, v)| s.camera.pixel_of(u, v)).is_some()
            });
            if !inside || t.projected_pixels < 300 {
                continue;
            }
            // Independent estimate: uniform samples over the silhouette disc (the cone of rays
            // that hit the sphere), cast through the whole scene.
            let axis = c.normalize();
            let half = (r / c.norm()).asin();
            let u = axis.cross(&Vector3::x()).normalize();
            let w = axis.cross(&u);
            let apple_prim = s.scene.world.primitives.iter().position(|p| p.kind == Kind::Apple(t.id)).unwrap() as u32;
            let (mut hidden, n) = (0, 2000);
            for _ in 0..n {
                // Uniform in solid angle within the cone.
                let cos_t = 1.0 - rng.random::<f64>() * (1.0 - half.cos());
                let sin_t = (1.0 - cos_t * cos_t).sqrt();
                let phi = rng.random::<f64>() * std::f64::consts::TAU;
                let d_cam = axis * cos_t + (u * phi.cos() + w * phi.sin()) * sin_t;
                let d = (v.t_base_camera.rotation * d_cam).cast::<f32>();
                let hit = s.scene.world.cast(origin.cast(), d, 30.0);
                if hit.and_then(|h| h.primitive) != Some(apple_prim) {
                    hidden += 1;
                }
            }
            let estimate = hidden as f64 / n as f64;
            worst = worst.max((estimate - t.occlusion).abs());
            assert!((estimate - t.occlusion).abs() < 0.05, "apple {}: pixels say {:.3}, rays say {estimate:.3}", t.id, t.occlusion);
            compared += 1;
        }
    }
    assert!(compared >= 5, "only {compared} apples compared");
    eprintln!("occlusion: {compared} apples, worst |pixels - rays| = {worst:.3}");
}

#[test]
fn bvh_hits_equal_brute_force() {
    let s = Session::new(&small_config(), 2).unwrap();
    let pose = s.scan_path(1)[0];
    let origin = Point3::from(pose.translation.vector).cast::<f32>();
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    for _ in 0..3000 {
        let d = (pose.rotation * pixel_ray(&s.camera, rng.random_range(0.0..640.0), rng.random_range(0.0..360.0))).cast::<f32>();
        let a = s.scene.world.cast(origin, d, 30.0);
        let b = s.scene.world.cast_brute_force(origin, d, 30.0);
        match (a, b) {
            // Two surfaces at the same distance (touching leaves) may resolve either way.
            (Some(a), Some(b)) => assert!(a.primitive == b.primitive || (a.t - b.t).abs() < 1e-5, "{a:?} vs {b:?}"),
            (a, b) => assert_eq!(a.is_some(), b.is_some()),
        }
    }
}

#[test]
fn camera_poses_come_from_the_arm_joints() {
    let s = Session::new(&small_config(), 1).unwrap();
    let planned = s.scan_path(3);
    let views = s.run_scan_path(3, |_| {}).unwrap();
    for (p, v) in planned.iter().zip(&views) {
        assert!((p.translation.vector - v.t_base_camera.translation.vector).norm() < 1e-9);
        assert!(p.rotation.angle_to(&v.t_base_camera.rotation) < 1e-9);
        assert_eq!(v.t_base_camera, s.camera_at(&v.joints));
    }
}

#[test]
fn colorized_sim_points_rarely_take_another_surfaces_colour() {
    let s = Session::new(&small_config(), 8).unwrap();
    let v = &s.run_scan_path(1, |_| {}).unwrap()[0];
    let (colored, stats) = colorize_view(&s, v, &Params::default());
    let w = s.camera.width as usize;
    let t_camera_lidar = s.t_camera_lidar_published;
    let (mut apple_points, mut apple_wrong, mut red_on_other) = (0, 0, 0);
    for (k, &i) in colored.source_index.iter().enumerate() {
        let p = v.lidar.points[i as usize];
        let q = t_camera_lidar * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let (u, vv) = s.camera.project([q.x, q.y, q.z], 0.0).unwrap();
        let (x, y) = s.camera.pixel_of(u, vv).unwrap();
        let shown = v.render.primitive[y as usize * w + x as usize];
        let own = v.lidar.primitive[i as usize].unwrap_or(NO_PRIMITIVE);
        let is_apple = |prim: u32| prim != NO_PRIMITIVE && matches!(s.scene.world.primitives[prim as usize].kind, Kind::Apple(_));
        if is_apple(own) {
            apple_points += 1;
            apple_wrong += usize::from(shown != own);
        } else if is_apple(shown) {
            red_on_other += 1;
        }
        let _ = colored.rgb[k];
    }
    eprintln!("colorize on sim: {stats:?}; apple points {apple_points}, with another surface's colour {apple_wrong}; other points with apple colour {red_on_other}");
    assert!(apple_points > 300);
    assert!((apple_wrong as f64) < 0.1 * apple_points as f64, "{apple_wrong} of {apple_points} apple points took another colour");
    assert!((red_on_other as f64) < 0.1 * apple_points as f64, "{red_on_other} non-apple points took an apple's colour");
}

#[test]
fn dataset_scan_round_trips() {
    let dir = common::scratch_dir("dataset");
    let s = Session::new(&small_config(), 6).unwrap();
    let v = &s.run_scan_path(1, |_| {}).unwrap()[0];
    let n = ff3d::sim::output::write_training_scan(&dir, "scan", &s, v, &Params::default()).unwrap();
    let bin = std::fs::read(dir.join("scan.bin")).unwrap();
    assert_eq!(bin.len(), n * 24);
    let labels: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("scan.json")).unwrap()).unwrap();
    let boxes = labels["boxes"].as_array().unwrap();
    assert!(!boxes.is_empty());
    for b in boxes {
        let d = b["diameter"].as_f64().unwrap();
        assert!((0.06..=0.095).contains(&d));
        assert_eq!(b["class"], "apple");
    }
    let f = |i: usize| f32::from_le_bytes(bin[i * 4..i * 4 + 4].try_into().unwrap());
    assert!((0..6).all(|k| f(k).is_finite()) && (3..6).all(|k| (0.0..=1.0).contains(&f(k))));

    // The hidden points travel beside the coloured ones; only a model that takes them loads them.
    let hidden = labels["hidden_points"].as_u64().unwrap() as usize;
    assert!(hidden > 0, "the scene has points hidden from the camera");
    assert_eq!(std::fs::read(dir.join("scan.hidden.bin")).unwrap().len(), hidden * 12);
    let plain_model = ff3d::model::config::ModelConfig::compact();
    let blue = ff3d::model::config::HIDDEN_POINT_RGB;
    let hidden_model = ff3d::model::config::ModelConfig { hidden_points_rgb: Some(blue), ..plain_model.clone() };
    let set = common::scratch_dir("dataset_loaded");
    std::fs::create_dir_all(set.join("scans")).unwrap();
    for ext in ["bin", "json", "hidden.bin"] {
        std::fs::copy(dir.join(format!("scan.{ext}")), set.join(format!("scans/scan.{ext}"))).unwrap();
    }
    let plain = ff3d::train::data::load_scan(&set, "scan", &plain_model).unwrap();
    assert_eq!((plain.xyz.len(), plain.left_out), (n, 0));
    let with = ff3d::train::data::load_scan(&set, "scan", &hidden_model).unwrap();
    assert_eq!((with.xyz.len(), with.left_out), (n + hidden, 0));
    assert!(with.rgb[n..].iter().all(|c| *c == blue));
    let added: u32 = with.boxes.iter().zip(&plain.boxes).map(|(a, b)| a.num_points - b.num_points).sum();
    let labelled: u64 = boxes.iter().map(|b| b["hidden_points"].as_u64().unwrap()).sum();
    assert_eq!(added as u64, labelled);
    // A NaN coordinate, an infinite colour and a point 10 km away (beyond the 1 cm grid's
    // 5.2 km) are left out and counted; the rest load as before.
    let mut bad = std::fs::read(set.join("scans/scan.bin")).unwrap();
    bad[0..4].copy_from_slice(&f32::NAN.to_le_bytes());
    bad[24 + 16..24 + 20].copy_from_slice(&f32::INFINITY.to_le_bytes());
    bad[48 + 8..48 + 12].copy_from_slice(&1e4f32.to_le_bytes());
    std::fs::write(set.join("scans/scan.bin"), &bad).unwrap();
    let edited = ff3d::train::data::load_scan(&set, "scan", &plain_model).unwrap();
    assert_eq!((edited.xyz.len(), edited.left_out), (n - 3, 3));
    assert_eq!(edited.xyz[..], plain.xyz[3..]);
    std::fs::remove_file(set.join("scans/scan.hidden.bin")).unwrap();
    let err = ff3d::train::data::load_scan(&set, "scan", &hidden_model).unwrap_err();
    assert!(err.contains("scan.hidden.bin"), "{err}");
}

#[test]
fn unreachable_views_are_an_error_not_a_wrong_pose() {
    let mut c = small_config();
    c.views.positions = vec![[2.5, 0.0, 0.3]];
    let s = Session::new(&c, 1).unwrap();
    let err = s.run_scan_path(1, |_| {}).err().unwrap();
    assert!(err.contains("cannot reach"), "{err}");
}


#[test]
fn forty_apples_and_neighbour_trees_fit_and_bad_configs_are_errors() {
    let mut c = small_config();
    c.scene.apples = 40;
    c.scene.neighbour_trees = true;
    let s = Session::new(&c, 21).unwrap();
    assert_eq!(s.scene.apples.len(), 40);
    for (i, a) in s.scene.apples.iter().enumerate() {
        assert!((0.06..=0.095).contains(&(2.0 * a.radius)));
        for b in &s.scene.apples[i + 1..] {
            assert!((a.centre - b.centre).norm() > a.radius + b.radius, "apples overlap");
        }
    }
    let v = &s.run_scan_path(1, |_| {}).unwrap()[0];
    assert!(v.truth.iter().filter(|t| t.visible).count() >= 10);
    let bad = |f: &dyn Fn(&mut SimConfig)| {
        let mut c = small_config();
        f(&mut c);
        Session::new(&c, 1).err().unwrap()
    };
    assert!(bad(&|c| c.camera.width = 0).contains("camera"));
    assert!(bad(&|c| c.lidar.pattern = "spiral".into()).contains("lidar.pattern"));
    assert!(bad(&|c| c.scene.apple_diameter_m = [0.1, 0.05]).contains("apple_diameter_m"));
    // Values a random draw cannot take (they panicked inside rand) or that would run for ever.
    assert!(bad(&|c| c.rig.calibration_error_m = 1e308).contains("calibration_error_m"));
    assert!(bad(&|c| c.rig.calibration_error_deg = f64::INFINITY).contains("calibration_error_deg"));
    assert!(bad(&|c| c.scene.exposure_jitter = 1e308).contains("exposure_jitter"));
    assert!(bad(&|c| c.scene.apple_colour_weights = [1e308, 1e308, 0.0]).contains("apple_colour_weights"));
    assert!(bad(&|c| c.scene.leaves = 100_000_000).contains("leaves"));
    assert!(bad(&|c| c.views.positions = vec![[f64::NAN, 0.0, 0.4]]).contains("positions"));
    let dir = common::scratch_dir("sim-config");
    let p = dir.join("c.json");
    std::fs::write(&p, r#"{"scene": {"apples": 12, "colour": 3}}"#).unwrap();
    assert!(ff3d::sim::scenario::load_config(Some(&p)).unwrap_err().contains("unknown field"));
    std::fs::write(&p, r#"{"scene": {"apples": 12}, "lidar": {"pattern": "raster"}}"#).unwrap();
    let c = ff3d::sim::scenario::load_config(Some(&p)).unwrap();
    assert_eq!((c.scene.apples, c.lidar.pattern.as_str(), c.scene.leaves), (12, "raster", 1400));
}

/// With `topics.image_transport: compressed` the simulated robot records its images as
/// image_transport's compressed plugin does (JPEG, quality 95, on `…/image_raw/compressed`), and
/// replay with the same setting maps the apples about as from the raw images.
#[test]
fn a_bag_with_jpeg_images_replays_about_as_the_raw_one() {
    let dir = common::test_bag_dir();
    let s = Session::new(&small_config(), 3).unwrap();
    let views = s.run_scan_path(2, |_| {}).unwrap();
    let mut raw_params = Params::default();
    raw_params.detect.grid_shifts = 1;
    let mut jpeg_params = raw_params.clone();
    jpeg_params.topics.image_transport = "compressed".into();
    let (raw_bag, jpeg_bag) = (dir.join("sim_raw_images.mcap"), dir.join("sim_jpeg_images.mcap"));
    write_bag(&s, &views, &raw_params, &raw_bag).unwrap();
    write_bag(&s, &views, &jpeg_params, &jpeg_bag).unwrap();
    let channels = ff3d::bag::BagReader::open(&jpeg_bag).unwrap().channels();
    let image = channels.iter().find(|c| c.topic.contains("image")).unwrap();
    assert_eq!((image.topic.as_str(), image.type_name.as_str()), ("/camera/color/image_raw/compressed", "sensor_msgs/msg/CompressedImage"));
    assert_eq!(channels.iter().filter(|c| c.topic.contains("image")).count(), 1);
    assert!(std::fs::metadata(&jpeg_bag).unwrap().len() < std::fs::metadata(&raw_bag).unwrap().len());

    let scratch = common::scratch_dir("jpeg_images");
    let run = |bag: &std::path::Path, params: &Params, out: &str| ff3d::node::replay::replay(bag, &scratch.join(out), params, false, |_| {}).unwrap();
    let (raw, jpeg) = (run(&raw_bag, &raw_params, "raw.mcap"), run(&jpeg_bag, &jpeg_params, "jpeg.mcap"));
    assert_eq!((jpeg.scans, jpeg.inputs.rejected.len()), (2, 0), "{:?}", jpeg.inputs.rejected);
    let (r, j) = (raw.accuracy.unwrap(), jpeg.accuracy.unwrap());
    assert!(r.found > 0 && j.found + 1 >= r.found, "found {} from JPEG, {} from raw", j.found, r.found);
    assert!((jpeg.detections as f64 - raw.detections as f64).abs() <= 0.2 * raw.detections as f64 + 1.0, "{} detections from JPEG, {} from raw", jpeg.detections, raw.detections);
    eprintln!("raw: {} detections, {} of {} found; JPEG: {} detections, {} found", raw.detections, r.found, r.apples, jpeg.detections, j.found);

    // Trials and training sets colour through the same JPEG round trip (`delivered_image`):
    // close to the render, not equal to it; the raw transport is the render itself.
    let render = &views[0].render.image;
    let through_jpeg = ff3d::sim::output::delivered_image(render, &jpeg_params).unwrap();
    let mean_abs = through_jpeg.data.iter().zip(&render.data).map(|(a, b)| a.abs_diff(*b) as f64).sum::<f64>() / render.data.len() as f64;
    assert!(through_jpeg.data != render.data && mean_abs < 3.0, "mean absolute difference {mean_abs}");
    assert!(matches!(ff3d::sim::output::delivered_image(render, &raw_params).unwrap(), std::borrow::Cow::Borrowed(_)));

    // Relative names are written as the node resolves them, under its namespace.
    let mut left = jpeg_params.clone();
    left.node.namespace = "/left".into();
    (left.topics.lidar, left.topics.image, left.topics.camera_info, left.topics.camera_pose, left.topics.tf_static, left.topics.ground_truth) = ("livox/lidar".into(), "camera/color/image_raw".into(), "camera/color/camera_info".into(), "camera_pose".into(), "tf_static".into(), "ff3d/ground_truth".into());
    let left_bag = scratch.join("left.mcap");
    write_bag(&s, &views, &left, &left_bag).unwrap();
    let mut topics: Vec<String> = ff3d::bag::BagReader::open(&left_bag).unwrap().channels().into_iter().map(|c| c.topic).collect();
    topics.sort();
    assert_eq!(topics, ["/left/camera/color/camera_info", "/left/camera/color/image_raw/compressed", "/left/camera_pose", "/left/ff3d/ground_truth", "/left/livox/lidar", "/left/tf_static"]);
}

/// The rosette's coverage as the README states it: the default prism rates (a ratio near φ) leave no
/// direction within 30° of the axis more than 2° from a ray in one scan; the rates before
/// session 53 (near 8/5) left about a quarter so after one scan and none after ten.
#[test]
fn the_rosettes_coverage_is_what_the_readme_says() {
    use ff3d::sim::sensors::{lidar_directions, LidarConfig};
    // Probes on a golden-angle spiral filling the 30° cone evenly.
    let probes: Vec<[f64; 3]> = (0..400)
        .map(|i| {
            let cos_t = 1.0 - (i as f64 + 0.5) / 400.0 * (1.0 - 30f64.to_radians().cos());
            let (sin_t, phi) = ((1.0 - cos_t * cos_t).sqrt(), i as f64 * 2.399_963);
            [cos_t, sin_t * phi.cos(), sin_t * phi.sin()]
        })
        .collect();
    let gap_share = |config: &LidarConfig, scans: u64| {
        let rays: Vec<[f64; 3]> = (0..scans).flat_map(|k| lidar_directions(config, k).unwrap()).map(|d| { let d = d.normalize(); [d.x, d.y, d.z] }).collect();
        let far = probes.iter().filter(|p| rays.iter().all(|r| p[0] * r[0] + p[1] * r[1] + p[2] * r[2] < 2f64.to_radians().cos())).count();
        far as f64 / probes.len() as f64
    };
    let default = LidarConfig::default();
    assert!((default.rosette_turns[0] / -default.rosette_turns[1] / 1.618_034 - 1.0).abs() < 3e-5, "{:?}", default.rosette_turns);
    assert_eq!(gap_share(&default, 1), 0.0);
    let near_eight_fifths = LidarConfig { rosette_turns: [97.618_034, -61.0], ..LidarConfig::default() };
    let (one, ten) = (gap_share(&near_eight_fifths, 1), gap_share(&near_eight_fifths, 10));
    assert!((0.2..0.35).contains(&one) && ten == 0.0, "rates near 8/5: {one} after one scan, {ten} after ten");
}

/// The bundled bags are what the README's commands write, byte for byte: a change to the
/// simulator, a message definition (bags carry the schema text) or the writer must come with
/// the bags regenerated (session 52 changed a comment in Fruit.msg and left the demo bag behind).
#[test]
fn the_bundled_bags_are_what_the_readmes_commands_write() {
    let dir = common::test_bag_dir();
    let root = env!("CARGO_MANIFEST_DIR");
    for (name, args) in [("orchard_demo.mcap", &["sim", "--seed", "1", "--views", "3"][..]), ("colorize_demo.mcap", &["synth"][..])] {
        let out = dir.join(format!("regenerated_{name}"));
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_ff3d")).current_dir(root).args(args).arg("--out").arg(&out).output().unwrap();
        assert!(o.status.success(), "ff3d {args:?}: {}", String::from_utf8_lossy(&o.stderr));
        let (bundled, fresh) = (std::fs::read(format!("{root}/bags/{name}")).unwrap(), std::fs::read(&out).unwrap());
        assert!(bundled == fresh, "bags/{name} is not what `ff3d {} --out bags/{name}` writes now ({} bytes against {}): regenerate it", args.join(" "), bundled.len(), fresh.len());
    }
}
