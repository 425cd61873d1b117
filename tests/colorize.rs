//! Colorization on an analytic scene whose right colour for every point is known exactly.

use ff3d::geometry::Iso;
use ff3d::sensor::colorize::{colorize, ColorizeParams};
use ff3d::sim::board::{BoardScene, Surface};

fn surface_of_colour(c: [u8; 3]) -> Surface {
    match c {
        [220, 30, 30] => Surface::Board,
        [20, 40, 200] | [60, 90, 160] => Surface::Wall,
        other => panic!("colour {other:?} belongs to no surface"),
    }
}

#[test]
fn parallax_hidden_points_never_take_the_foreground_colour() {
    let scene = BoardScene::new(640, 360);
    let image = scene.render();
    let (points, surfaces) = scene.lidar_scan(320, 180, 0.62, 0.36);
    let t = scene.t_camera_lidar();
    let (colored, stats) = colorize(&points, &t, &scene.camera, &image, &ColorizeParams::default()).unwrap();
    assert_eq!(stats.input, points.len());
    assert_eq!(stats.colored + stats.behind + stats.outside + stats.occluded, stats.input);

    let mut hidden_truth = 0;
    let mut visible_dropped = 0;
    let mut wrong = 0;
    for (i, p) in points.iter().enumerate() {
        let pc = t * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let in_image = scene.camera.project([pc.x, pc.y, pc.z], 0.05).and_then(|(u, v)| scene.camera.pixel_of(u, v)).is_some();
        if in_image && !scene.camera_sees([pc.x, pc.y, pc.z], surfaces[i]) {
            hidden_truth += 1;
        }
        if in_image && scene.camera_sees([pc.x, pc.y, pc.z], surfaces[i]) && !colored.source_index.contains(&(i as u32)) {
            visible_dropped += 1;
        }
    }
    for (k, &i) in colored.source_index.iter().enumerate() {
        if surface_of_colour(colored.rgb[k]) != surfaces[i as usize] {
            wrong += 1;
        }
    }
    assert!(hidden_truth > 500, "the scene must have parallax-hidden points ({hidden_truth})");
    assert_eq!(wrong, 0, "points coloured with another surface's colour");
    assert!(stats.occluded >= hidden_truth, "every hidden point is dropped");
    // The hidden points are kept apart, for a detector that takes them, and none is also coloured.
    assert_eq!(colored.hidden_xyz.len(), stats.occluded);
    let coloured_bits: std::collections::HashSet<[u32; 3]> = colored.xyz.iter().map(|p| p.map(f32::to_bits)).collect();
    assert!(colored.hidden_xyz.iter().all(|p| !coloured_bits.contains(&p.map(f32::to_bits))), "a point is both hidden and coloured");
    // Conservative at the board's silhouette only: few visible points are lost.
    assert!((visible_dropped as f64) < 0.02 * stats.colored as f64, "{visible_dropped} visible points dropped");

    // Without the test, hidden wall points take the board's red: the test is what saves them.
    let off = ColorizeParams { occlusion_test: false, ..Default::default() };
    let (naive, _) = colorize(&points, &t, &scene.camera, &image, &off).unwrap();
    let naive_wrong = naive.source_index.iter().enumerate().filter(|(k, i)| surface_of_colour(naive.rgb[*k]) != surfaces[**i as usize]).count();
    assert!(naive_wrong > 500, "naive colorization would be wrong for {naive_wrong} points");
}

#[test]
fn behind_and_outside_points_are_counted() {
    let scene = BoardScene::new(320, 180);
    let image = scene.render();
    let points = [[0.0f32, 0.0, 1.0], [0.0, 0.0, -1.0], [0.0, 0.0, 0.01], [50.0, 0.0, 1.0], [0.0, -40.0, 1.0]];
    let (c, stats) = colorize(&points, &Iso::identity(), &scene.camera, &image, &ColorizeParams::default()).unwrap();
    assert_eq!((stats.colored, stats.behind, stats.outside, stats.occluded), (1, 2, 2, 0));
    assert_eq!(c.source_index, [0]);
    assert_eq!(c.xyz[0], [0.0, 0.0, 1.0]);
}

#[test]
fn image_size_must_match_camera_info() {
    let scene = BoardScene::new(320, 180);
    let other = BoardScene::new(160, 90).render();
    assert!(colorize(&[[0.0, 0.0, 1.0]], &Iso::identity(), &scene.camera, &other, &ColorizeParams::default()).is_err());
}

#[test]
fn the_detector_takes_hidden_points_only_when_its_model_was_trained_with_them() {
    use ff3d::infer::detector_input;
    use ff3d::sensor::colorize::ColoredPoints;
    let colored = ColoredPoints {
        xyz: vec![[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [0.2, 0.0, 1.0]],
        rgb: vec![[255, 0, 0], [0, 255, 0], [0, 0, 0]],
        source_index: vec![0, 1, 2],
        hidden_xyz: vec![[0.0, 0.1, 1.5], [0.1, 0.1, 1.5]],
    };
    let plain = ff3d::model::config::ModelConfig::compact();
    let blue = ff3d::model::config::HIDDEN_POINT_RGB;
    let with_hidden = ff3d::model::config::ModelConfig { hidden_points_rgb: Some(blue), ..plain.clone() };
    let ff3d::infer::DetectorInput { xyz, rgb, .. } = detector_input(&colored, &plain, usize::MAX, 0.0);
    assert_eq!(xyz, colored.xyz);
    assert_eq!(rgb, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]);
    let ff3d::infer::DetectorInput { xyz, rgb, .. } = detector_input(&colored, &with_hidden, usize::MAX, 0.0);
    assert_eq!(xyz.len(), 5);
    assert_eq!(&xyz[3..], &colored.hidden_xyz[..]);
    assert_eq!(&rgb[3..], &[blue, blue]);
    // Thinning spans both kinds of point and keeps at most max_points.
    let ff3d::infer::DetectorInput { xyz, rgb, .. } = detector_input(&colored, &with_hidden, 3, 0.0);
    assert_eq!((xyz.len(), rgb.len()), (3, 3));
    assert_eq!(xyz, [colored.xyz[0], colored.xyz[2], colored.hidden_xyz[1]]);
}

#[test]
fn points_beyond_the_detector_grid_are_left_out_and_counted() {
    use ff3d::infer::detector_input;
    use ff3d::sensor::colorize::ColoredPoints;
    // The voxel hash holds indices below 2^19: at 1 cm that is 5.2 km. A corrupt cloud can put
    // points farther (or at 1e30 m); voxelize would drop them uncounted.
    let config = ff3d::model::config::ModelConfig::compact();
    let reach = config.grid_reach_m();
    assert!(reach > 5000.0 && reach < 5300.0, "{reach}");
    let colored = ColoredPoints {
        xyz: vec![[0.0, 0.0, 1.0], [0.0, 0.0, 1e7], [0.1, 0.0, 1.0], [reach, 0.0, 1.0], [-1e30, 0.0, 1.0], [0.0, reach * 0.99, 2.0]],
        rgb: vec![[255, 0, 0]; 6],
        source_index: (0..6).collect(),
        hidden_xyz: vec![[0.0, 0.0, 2e4], [0.0, 0.1, 1.5]],
    };
    let input = detector_input(&colored, &config, usize::MAX, 0.0);
    assert_eq!(input.xyz, [colored.xyz[0], colored.xyz[2], colored.xyz[5]]);
    assert_eq!((input.outside_grid, input.before_thinning), (3, 3));
    // Every point left is one voxelize keeps; the hidden ones count only when the model takes them.
    assert_eq!(ff3d::sparse::voxelize(&input.xyz, &input.rgb, config.voxel_size).dropped, 0);
    let with_hidden = ff3d::model::config::ModelConfig { hidden_points_rgb: Some(ff3d::model::config::HIDDEN_POINT_RGB), ..config.clone() };
    let input = detector_input(&colored, &with_hidden, 2, 0.0);
    assert_eq!((input.outside_grid, input.before_thinning, input.xyz.len()), (4, 4, 2));
    // detect.max_range_m: points farther than it from the camera are left out and counted
    // apart from those beyond the grid: at 1.8 m the point 0.99 of the grid's reach away goes;
    // those at 1 m and the hidden one at 1.503 m stay.
    let input = detector_input(&colored, &with_hidden, usize::MAX, 1.8);
    assert_eq!((input.outside_grid, input.beyond_range, input.before_thinning), (4, 1, 3));
    assert_eq!(input.xyz, [colored.xyz[0], colored.xyz[2], colored.hidden_xyz[1]]);
    // The range is from the camera, the boundary kept: a point exactly at it stays.
    let at = ColoredPoints { xyz: vec![[0.0, 0.0, 1.8], [0.0, 0.0, 1.81]], rgb: vec![[0, 0, 0]; 2], source_index: vec![0, 1], hidden_xyz: vec![] };
    let input = detector_input(&at, &config, usize::MAX, 1.8);
    assert_eq!((input.xyz.len(), input.beyond_range), (1, 1));
    // The default (10 m) is past the simulated Lidar's 8 m range, so the trials keep every point.
    assert_eq!(ff3d::params::Params::default().detect.max_range_m, 10.0);
    assert!(ff3d::sim::sensors::LidarConfig::default().max_range_m < 10.0);
    // The margin holds the test-time grid shift at its largest: the coarsest finest head any
    // valid config can have (stem downsample, eight stages, the head on the last).
    let coarsest = ff3d::model::config::ModelConfig { stem_downsample: true, stage_channels: vec![8; 8], stage_blocks: vec![1; 8], decoder_from: 7, head_levels: 1, ..config.clone() };
    coarsest.validate().unwrap();
    for c in [&config, &coarsest] {
        let edge = f32::from_bits(c.grid_reach_m().to_bits() - 1);
        let kept = ColoredPoints { xyz: vec![[edge; 3]], rgb: vec![[0, 0, 0]], source_index: vec![0], hidden_xyz: vec![] };
        let input = detector_input(&kept, c, usize::MAX, 0.0);
        assert_eq!(input.outside_grid, 0);
        let shift = c.half_head_cell() as f32;
        let shifted: Vec<[f32; 3]> = input.xyz.iter().map(|p| p.map(|x| x + shift)).collect();
        assert_eq!(ff3d::sparse::voxelize(&shifted, &input.rgb, c.voxel_size).dropped, 0, "{}", c.name);
        // One finest head stride beyond the margin would not hold it.
        let beyond: Vec<[f32; 3]> = input.xyz.iter().map(|p| p.map(|x| x + 3.0 * shift)).collect();
        assert_eq!(ff3d::sparse::voxelize(&beyond, &input.rgb, c.voxel_size).dropped, 1, "{}", c.name);
    }
}

#[test]
fn a_window_of_scans_keeps_each_coloured_point_on_its_own_return() {
    // Two scans of the board, the second with another rosette phase (a subset of rays).
    let scene = BoardScene::new(640, 360);
    let image = scene.render();
    let t = scene.t_camera_lidar();
    let mut window = ff3d::sensor::colorize::ScanWindow::default();
    let mut singles = Vec::new();
    for (w, h) in [(320, 180), (160, 90)] {
        let (points, _) = scene.lidar_scan(w, h, 0.62, 0.36);
        let (colored, _) = colorize(&points, &t, &scene.camera, &image, &ColorizeParams::default()).unwrap();
        singles.push((points.len(), colored.xyz.len(), colored.hidden_xyz.len()));
        window.add(&points, colored);
    }
    let (lidar, merged) = window.take();
    assert_eq!(lidar.len(), singles[0].0 + singles[1].0);
    assert_eq!((merged.xyz.len(), merged.rgb.len(), merged.source_index.len()), (singles[0].1 + singles[1].1, singles[0].1 + singles[1].1, singles[0].1 + singles[1].1));
    assert_eq!(merged.hidden_xyz.len(), singles[0].2 + singles[1].2);
    assert!(merged.source_index[singles[0].1..].iter().all(|i| *i as usize >= singles[0].0), "the second scan's points index its own returns");
    // Each coloured point is its return seen from the camera.
    for (k, &i) in merged.source_index.iter().enumerate() {
        let p = lidar[i as usize];
        let pc = t * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let q = merged.xyz[k];
        assert!((pc.x - q[0] as f64).abs() < 1e-5 && (pc.y - q[1] as f64).abs() < 1e-5 && (pc.z - q[2] as f64).abs() < 1e-5, "point {k}");
    }
    assert_eq!(window.scans, 0, "taken: the window starts again");
}
