//! The approximate-time synchronizer, message orders worked by hand.

use ff3d::sensor::sync::{ApproxSync, SyncEvent};

const MS: u64 = 1_000_000;

type Sync = ApproxSync<&'static str, &'static str, &'static str>;

/// (cloud, image, pose) of each match, `-` for no pose; drops as `drop:REASON`.
fn show(events: Vec<SyncEvent<&'static str, &'static str, &'static str>>) -> Vec<String> {
    events
        .into_iter()
        .map(|e| match e {
            SyncEvent::Matched(m) => format!("{}+{}+{}", m.cloud.value, m.image.value, m.pose.map_or("-", |p| p.value)),
            SyncEvent::Dropped { reason, .. } => format!("drop:{reason:?}"),
        })
        .collect()
}

#[test]
fn a_pose_arriving_after_the_image_still_joins_its_cloud() {
    // Over DDS the pose of a scan can come after its image: the cloud waits for it even when
    // a pose is optional, once a pose stream exists.
    let mut s: Sync = ApproxSync::new(0.05, false, 8);
    assert!(show(s.push_pose(0, "p0")).is_empty(), "no cloud yet");
    assert!(show(s.push_cloud(100 * MS, "c1")).is_empty());
    assert!(show(s.push_image(100 * MS, "i1")).is_empty(), "the pose of 100 ms has not come");
    assert_eq!(show(s.push_pose(100 * MS, "p1")), ["c1+i1+p1"]);
    assert_eq!(s.stats.matched, 1);
    assert_eq!(s.stats.matched_without_pose, 0);
}

#[test]
fn without_any_pose_clouds_wait_for_the_next_until_the_setup_is_camera_only() {
    let mut s: Sync = ApproxSync::new(0.05, false, 8);
    // The first clouds wait a Lidar period: their pose may still be on its way.
    let names = ["c0", "c1", "c2", "c3", "c4"];
    let mut matched = Vec::new();
    for (k, name) in names.iter().enumerate() {
        let t = (k as u64 + 1) * 100 * MS;
        matched.extend(show(s.push_cloud(t, name)));
        matched.extend(show(s.push_image(t + MS, ["i0", "i1", "i2", "i3", "i4"][k])));
        let expected: &[&str] = match k {
            0 => &[],
            1 => &["c0+i0+-"],
            2 => &["c0+i0+-", "c1+i1+-"],
            // c2 goes at c3 as the first two did; then three clouds went without any pose:
            // camera only, c3 and the rest match on their image.
            3 => &["c0+i0+-", "c1+i1+-", "c2+i2+-", "c3+i3+-"],
            _ => &["c0+i0+-", "c1+i1+-", "c2+i2+-", "c3+i3+-", "c4+i4+-"],
        };
        assert_eq!(matched, expected, "after {name}");
    }
    assert_eq!(s.stats.matched_without_pose, 5);
}

#[test]
fn a_lagging_pose_stream_lets_the_cloud_go_at_the_next_cloud() {
    let mut s: Sync = ApproxSync::new(0.05, false, 8);
    s.push_pose(0, "p0");
    assert!(show(s.push_cloud(100 * MS, "c1")).is_empty());
    assert!(show(s.push_image(100 * MS, "i1")).is_empty());
    // The next cloud: the first has waited a whole Lidar period for its pose.
    assert_eq!(show(s.push_cloud(200 * MS, "c2")), ["c1+i1+-"]);
    assert_eq!(s.stats.matched_without_pose, 1);
    // The second's image and pose, in the other order.
    assert!(show(s.push_image(200 * MS, "i2")).is_empty());
    assert_eq!(show(s.push_pose(201 * MS, "p2")), ["c2+i2+p2"]);
    assert_eq!((s.stats.matched, s.stats.matched_without_pose), (2, 1));
}

#[test]
fn a_required_pose_waits_and_a_missing_one_drops_the_cloud() {
    let mut s: Sync = ApproxSync::new(0.05, true, 8);
    assert!(show(s.push_cloud(100 * MS, "c1")).is_empty());
    assert!(show(s.push_image(100 * MS, "i1")).is_empty());
    assert!(show(s.push_cloud(200 * MS, "c2")).is_empty(), "a required pose does not give up at the next cloud");
    // The first pose is 60 ms late: out of the slop for c1, too early for c2.
    assert_eq!(show(s.push_pose(160 * MS, "p1")), ["drop:NoPoseWithinSlop"]);
    assert_eq!(s.stats.no_pose, 1);
    assert!(show(s.push_image(200 * MS, "i2")).is_empty());
    assert_eq!(show(s.push_pose(205 * MS, "p2")), ["c2+i2+p2"]);
}

#[test]
fn the_nearest_image_and_pose_within_the_slop_are_taken() {
    let mut s: Sync = ApproxSync::new(0.05, false, 8);
    s.push_pose(60 * MS, "p_far");
    s.push_pose(95 * MS, "p_near");
    s.push_image(40 * MS, "i_out_of_slop");
    s.push_image(90 * MS, "i_near");
    assert!(show(s.push_cloud(100 * MS, "c1")).is_empty(), "nothing at or after 100 ms yet");
    s.push_pose(130 * MS, "p_after");
    assert_eq!(show(s.push_image(140 * MS, "i_after")), ["c1+i_near+p_near"]);
}

#[test]
fn no_image_within_the_slop_drops_and_old_clouds_are_late() {
    let mut s: Sync = ApproxSync::new(0.05, false, 8);
    assert!(show(s.push_cloud(100 * MS, "c1")).is_empty());
    assert!(show(s.push_pose(100 * MS, "p1")).is_empty());
    assert_eq!(show(s.push_image(200 * MS, "i2")), ["drop:NoImageWithinSlop"]);
    assert!(show(s.push_cloud(200 * MS, "c2")).is_empty(), "waits for its pose");
    assert_eq!(show(s.push_pose(200 * MS, "p2")), ["c2+i2+p2"]);
    assert_eq!(show(s.push_cloud(150 * MS, "c_old")), ["drop:Late"]);
    assert_eq!((s.stats.no_image, s.stats.late, s.stats.matched), (1, 1, 1));
}

#[test]
fn with_one_pending_cloud_a_new_cloud_releases_the_waiting_one() {
    let mut s: Sync = ApproxSync::new(0.05, false, 1);
    s.push_pose(0, "p0");
    s.push_cloud(100 * MS, "c1");
    assert!(show(s.push_image(100 * MS, "i1")).is_empty());
    // Not dropped for the queue: c1's pose is not coming, so c2 lets it go without one.
    assert_eq!(show(s.push_cloud(200 * MS, "c2")), ["c1+i1+-"]);
    assert_eq!((s.stats.queue_full, s.stats.matched_without_pose), (0, 1));
    // Without its image yet, the older of two clouds is dropped.
    s.push_cloud(300 * MS, "c3");
    assert_eq!(s.stats.queue_full, 1);
}

#[test]
fn more_waiting_clouds_than_max_pending_drop_the_oldest() {
    let mut s: Sync = ApproxSync::new(0.05, true, 2);
    s.push_cloud(100 * MS, "c1");
    s.push_cloud(200 * MS, "c2");
    assert_eq!(show(s.push_cloud(300 * MS, "c3")), ["drop:QueueFull"]);
    assert_eq!(s.pending(), 2);
    // End of a bag: what waits is matched with what came, or dropped.
    s.push_image(200 * MS, "i2");
    let out = show(s.flush());
    assert_eq!(out, ["drop:NoPoseWithinSlop", "drop:NoImageWithinSlop"]);
}

/// The demo bag's messages as node inputs, by topic.
fn demo_inputs() -> (Vec<ff3d::node::core::Input>, Vec<[ff3d::node::core::Input; 3]>) {
    use ff3d::node::core::Input;
    let reader = ff3d::bag::BagReader::open(concat!(env!("CARGO_MANIFEST_DIR"), "/bags/orchard_demo.mcap")).unwrap();
    let (mut setup, mut clouds, mut images, mut poses) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for m in reader.messages(&[]).unwrap() {
        let m = m.unwrap();
        match m.channel.topic.as_str() {
            "/livox/lidar" => clouds.push(Input::Cloud(m.decode().unwrap())),
            "/camera/color/image_raw" => images.push(Input::Image(m.decode().unwrap())),
            "/camera_pose" => poses.push(Input::Pose(m.decode().unwrap())),
            "/camera/color/camera_info" => setup.push(Input::CameraInfo(m.decode().unwrap())),
            "/tf_static" => setup.push(Input::TfStatic(m.decode().unwrap())),
            _ => {}
        }
    }
    assert_eq!((clouds.len(), images.len(), poses.len()), (3, 3, 3));
    let scans = clouds.into_iter().zip(images).zip(poses).map(|((c, i), p)| [c, i, p]).collect();
    (setup, scans)
}

#[test]
fn the_node_input_stage_keeps_each_scans_pose_in_any_arrival_order() {
    // Each scan's cloud (0), image (1) and pose (2) fed in this order, the same for all three
    // scans; the pose stream exists only from the first pose on.
    for order in [[0, 1, 2], [2, 0, 1], [1, 2, 0], [0, 2, 1], [1, 0, 2], [2, 1, 0]] {
        let params = ff3d::params::Params::default();
        let mut stage = ff3d::node::core::InputStage::new(&params).unwrap();
        let (setup, scans) = demo_inputs();
        let mut out = Vec::new();
        for m in setup {
            out.extend(stage.push(m));
        }
        for scan in scans {
            let mut scan = scan.map(Some);
            for k in order {
                out.extend(stage.push(scan[k].take().unwrap()));
            }
        }
        out.extend(stage.flush());
        assert_eq!(out.len(), 3, "order {order:?}");
        assert!(out.iter().all(|s| s.pose.is_some()), "order {order:?}: a scan lost its pose");
        assert_eq!(stage.sync_stats().matched_without_pose, 0);
    }
}

#[test]
fn a_time_reset_matches_the_waiting_cloud_and_keeps_the_new_time_lines_messages() {
    use ff3d::node::core::Input;
    let params = ff3d::params::Params::default();
    let mut stage = ff3d::node::core::InputStage::new(&params).unwrap();
    let (setup, scans) = demo_inputs();
    for m in setup {
        stage.push(m);
    }
    let mut scans = scans.into_iter();
    let [c0, i0, p0] = scans.next().unwrap();
    assert_eq!(stage.push(p0).len() + stage.push(c0).len() + stage.push(i0).len(), 1, "a complete scan matches at once");
    // The second scan's pose never comes; then the bag restarts an hour earlier, its image
    // and pose before its cloud.
    let [c1, i1, _] = scans.next().unwrap();
    assert!(stage.push(c1).is_empty() && stage.push(i1).is_empty(), "the cloud waits for its pose");
    let [Input::Cloud(mut c2), Input::Image(mut i2), Input::Pose(mut p2)] = scans.next().unwrap() else { panic!("cloud, image, pose") };
    c2.header.stamp.sec -= 3600;
    i2.header.stamp.sec -= 3600;
    p2.header.stamp.sec -= 3600;
    assert!(stage.push(Input::Image(i2)).is_empty() && stage.push(Input::Pose(p2)).is_empty());
    let out = stage.push(Input::Cloud(c2));
    assert_eq!(out.len(), 2, "the waiting cloud goes on, then the new one with its image and pose");
    assert!(out[0].pose.is_none() && out[1].pose.is_some());
    assert!(out[1].cloud.header.stamp.sec + 3000 < out[0].cloud.header.stamp.sec, "the second is the new time line's");
    assert_eq!(stage.counters.time_resets, 1);
    assert_eq!(stage.sync_stats().matched_without_pose, 1);
    assert_eq!(stage.pending(), 0);
}

#[test]
fn a_bad_transform_in_tf_static_leaves_the_messages_other_transforms() {
    // robot_state_publisher sends all static transforms in one message: a broken one (a zero
    // quaternion) placed before the camera's must be counted by its frame and not take the
    // camera-Lidar extrinsic with it.
    use ff3d::msgs::TFMessage;
    use ff3d::node::core::Input;
    let params = ff3d::params::Params::default();
    let mut stage = ff3d::node::core::InputStage::new(&params).unwrap();
    let (setup, scans) = demo_inputs();
    for m in setup {
        let m = match m {
            Input::TfStatic(tf) => {
                let mut bad = tf.transforms[0].clone();
                bad.child_frame_id = "broken_link".into();
                bad.transform.rotation = ff3d::msgs::Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 0.0 };
                Input::TfStatic(TFMessage { transforms: std::iter::once(bad).chain(tf.transforms).collect() })
            }
            other => other,
        };
        assert!(stage.push(m).is_empty());
    }
    let mut out = Vec::new();
    for scan in scans {
        for m in scan {
            out.extend(stage.push(m));
        }
    }
    assert_eq!(out.len(), 3);
    assert!(out.iter().all(|s| !s.extrinsic_from_params), "the camera's transform came after the bad one and was kept");
    assert_eq!(stage.counters.extrinsic_from_params, 0);
    let rejected: Vec<_> = stage.counters.rejected.iter().collect();
    assert_eq!(rejected.len(), 1, "{rejected:?}");
    assert!(rejected[0].0.starts_with("/tf_static: transform ") && rejected[0].0.contains("-> broken_link"), "{rejected:?}");
    assert_eq!(*rejected[0].1, 1);
}

#[test]
fn an_image_or_pose_stamped_far_ahead_does_not_release_clouds_before_their_own() {
    // One image and one pose with a broken stamp (years ahead) must not stand in for "a message
    // at or after the cloud has come": each cloud still waits for, and gets, its own.
    for bad_pose in [false, true] {
        let mut s: Sync = ApproxSync::new(0.05, true, 8);
        if bad_pose {
            s.push_pose(4_000_000_000 * 1_000_000_000, "p_bad");
        } else {
            s.push_image(4_000_000_000 * 1_000_000_000, "i_bad");
        }
        let mut matched = Vec::new();
        for (k, (c, i, p)) in [("c1", "i1", "p1"), ("c2", "i2", "p2"), ("c3", "i3", "p3"), ("c4", "i4", "p4"), ("c5", "i5", "p5")].into_iter().enumerate() {
            let t = (k as u64 + 1) * 100 * MS;
            // The message with the good stamp of the bad one's kind comes last, so only it can
            // complete the scan.
            matched.extend(show(s.push_cloud(t, c)));
            if bad_pose {
                matched.extend(show(s.push_image(t, i)));
                matched.extend(show(s.push_pose(t, p)));
            } else {
                matched.extend(show(s.push_pose(t, p)));
                matched.extend(show(s.push_image(t, i)));
            }
        }
        assert_eq!(matched, ["c1+i1+p1", "c2+i2+p2", "c3+i3+p3", "c4+i4+p4", "c5+i5+p5"], "bad pose: {bad_pose}");
        assert_eq!((s.stats.no_image, s.stats.no_pose), (0, 0));
    }
}

#[test]
fn a_cloud_stamped_far_ahead_does_not_release_the_clouds_before_it_without_their_poses() {
    // A pose is optional (the default), so the next cloud releases a cloud still waiting for
    // its pose; a cloud with a broken stamp (years ahead) is not the next one of any.
    let mut s: Sync = ApproxSync::new(0.05, false, 8);
    s.push_pose(0, "p0");
    assert!(show(s.push_cloud(4_000_000_000 * 1_000_000_000, "c_bad")).is_empty());
    let mut matched = Vec::new();
    for (k, (c, i, p)) in [("c1", "i1", "p1"), ("c2", "i2", "p2"), ("c3", "i3", "p3")].into_iter().enumerate() {
        let t = (k as u64 + 1) * 100 * MS;
        matched.extend(show(s.push_cloud(t, c)));
        matched.extend(show(s.push_image(t, i)));
        matched.extend(show(s.push_pose(t, p)));
    }
    assert_eq!(matched, ["c1+i1+p1", "c2+i2+p2", "c3+i3+p3"]);
    assert_eq!(s.stats.matched_without_pose, 0);
    // The broken one waits for an image that never comes; a bag's end drops it, counted.
    assert_eq!(s.pending(), 1);
    assert_eq!(show(s.flush()), ["drop:NoImageWithinSlop"]);

    // A real gap over 10 s (the Lidar paused) while the poses stopped: the cloud after the gap
    // does not release the waiting one, the one after that does.
    let mut s: Sync = ApproxSync::new(0.05, false, 8);
    s.push_pose(0, "p0");
    assert!(show(s.push_cloud(100 * MS, "c1")).is_empty() && show(s.push_image(100 * MS, "i1")).is_empty());
    assert!(show(s.push_cloud(12_100 * MS, "c2")).is_empty());
    assert!(show(s.push_image(12_100 * MS, "i2")).is_empty());
    assert_eq!(show(s.push_cloud(12_200 * MS, "c3")), ["c1+i1+-", "c2+i2+-"]);
}

#[test]
fn tf_static_refuses_self_transforms_empty_frames_and_loops_and_a_fallback_says_why() {
    // A frame its own parent, an empty child and an edge back up the chain would each break
    // the camera-Lidar lookup (tf2 refuses the first two): refused and counted under
    // /tf_static, the camera's transform kept.
    use ff3d::msgs::TFMessage;
    use ff3d::node::core::Input;
    let params = ff3d::params::Params::default();
    let (setup, scans) = demo_inputs();
    let feed_with = |params: &ff3d::params::Params, setup: Vec<Input>, scans: Vec<[Input; 3]>| {
        let mut stage = ff3d::node::core::InputStage::new(params).unwrap();
        for m in setup {
            assert!(stage.push(m).is_empty());
        }
        let mut out = Vec::new();
        for scan in scans {
            for m in scan {
                out.extend(stage.push(m));
            }
        }
        (stage, out)
    };
    let feed = |setup: Vec<Input>, scans: Vec<[Input; 3]>| feed_with(&params, setup, scans);
    let with_bad: Vec<Input> = setup
        .iter()
        .cloned()
        .map(|m| match m {
            Input::TfStatic(tf) => {
                let good = tf.transforms[0].clone();
                let (parent, child) = (good.header.frame_id.clone(), good.child_frame_id.clone());
                let mut own_parent = good.clone();
                own_parent.header.frame_id = child.clone();
                let mut empty = good.clone();
                empty.child_frame_id = String::new();
                let mut back_up = good.clone();
                (back_up.header.frame_id, back_up.child_frame_id) = (child, parent);
                Input::TfStatic(TFMessage { transforms: vec![good, own_parent, empty, back_up] })
            }
            other => other,
        })
        .collect();
    let (stage, out) = feed(with_bad, scans.clone());
    assert_eq!(out.len(), 3);
    assert!(out.iter().all(|s| !s.extrinsic_from_params), "{:?}", stage.counters);
    let rejected: Vec<&String> = stage.counters.rejected.keys().collect();
    assert_eq!(rejected.len(), 3, "{rejected:?}");
    assert!(rejected.iter().all(|k| k.starts_with("/tf_static: transform ") && k.contains("refused")), "{rejected:?}");
    assert!(rejected.iter().any(|k| k.contains("its own parent")) && rejected.iter().any(|k| k.contains("empty")) && rejected.iter().any(|k| k.contains("loop")), "{rejected:?}");

    // No transform reaches the cloud's frame: the parameters colour it, and the counters say
    // why; with the parameters at their identity default (nobody set them) the scans are
    // skipped and counted instead, not coloured and mapped with a made-up extrinsic.
    let unrelated: Vec<Input> = setup
        .into_iter()
        .map(|m| match m {
            Input::TfStatic(mut tf) => {
                tf.transforms.truncate(1);
                tf.transforms[0].child_frame_id = "some_other_link".into();
                Input::TfStatic(tf)
            }
            other => other,
        })
        .collect();
    let (stage, out) = feed(unrelated.clone(), scans.clone());
    assert!(out.is_empty(), "{} scans coloured with the identity nobody set", out.len());
    assert_eq!(stage.counters.rejected.get(&format!("/livox/lidar: {}", ff3d::node::core::EXTRINSIC_NOT_YET)), Some(&3), "{:?}", stage.counters.rejected);
    assert_eq!(stage.counters.extrinsic_from_params, 0);
    let mut calibrated = params.clone();
    calibrated.apply_overrides(&["extrinsic.translation:=[0.0, -0.05, 0.02]"]).unwrap();
    let (stage, out) = feed_with(&calibrated, unrelated, scans);
    assert!(out.len() == 3 && out.iter().all(|s| s.extrinsic_from_params));
    assert_eq!(stage.counters.extrinsic_from_params, 3);
    let why = stage.counters.extrinsic_from_params_reason.clone().unwrap();
    assert!(why.contains("no transform chain connects") && why.contains("some_other_link"), "{why}");
}

#[test]
fn rejection_reasons_that_carry_values_stay_bounded_and_every_one_is_counted() {
    // A pose publisher sending quaternions that are not unit, each with its own norm in the
    // error text, must not grow the counters for ever; every message is still counted.
    use ff3d::msgs::{Header, Pose, PoseStamped, Point, Quaternion};
    use ff3d::node::core::{Input, MAX_REASONS};
    let mut stage = ff3d::node::core::InputStage::new(&ff3d::params::Params::default()).unwrap();
    for i in 0..10_000 {
        let pose = Pose { position: Point { x: 0.0, y: 0.0, z: 0.0 }, orientation: Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.5 + i as f64 * 1e-4 } };
        let stamped = Header::new(ff3d::msgs::Time { sec: 1_800_000_000 + i, nanosec: 0 }, "");
        stage.push(Input::Pose(PoseStamped { header: stamped, pose }));
    }
    assert_eq!(stage.counters.malformed(), 10_000);
    let keys: Vec<&String> = stage.counters.rejected.keys().collect();
    assert!(keys.len() <= MAX_REASONS + 1, "{} reasons", keys.len());
    assert_eq!(stage.counters.rejected.get("/camera_pose: further reasons (beyond the first 32 distinct ones)"), Some(&(10_000 - MAX_REASONS as u64)), "{keys:?}");
    assert!(stage.counters.last_rejected.starts_with("/camera_pose: ") && stage.counters.last_rejected.contains("2.4999"), "the newest, in full: {}", stage.counters.last_rejected);
}

#[test]
fn a_fast_pose_stream_still_has_the_pose_of_a_cloud_that_arrives_late() {
    // An arm's poses at 500 Hz; the cloud, stamped at its frame's start, arrives 200 ms later.
    let mut s: ApproxSync<&'static str, &'static str, u64> = ApproxSync::new(0.05, true, 8);
    s.push_image(0, "i0");
    for k in 0..=200u64 {
        assert!(s.push_pose(k * MS, k).is_empty());
    }
    let events = s.push_cloud(0, "c0");
    let matched: Vec<_> = events.into_iter().filter_map(|e| if let SyncEvent::Matched(m) = e { Some(m) } else { None }).collect();
    assert_eq!(matched.len(), 1, "{:?}", s.stats);
    assert_eq!(matched[0].pose.as_ref().map(|p| p.value), Some(0), "the pose nearest the cloud's stamp");
}

#[test]
fn the_camera_frame_is_the_images_and_a_pose_in_another_frame_is_refused() {
    // image_geometry's convention: the camera frame is the image's header.frame_id
    // (CameraInfo's when the image names none), not a parameter. The demo's camera frame
    // renamed everywhere but in `frames.camera`: the extrinsic still comes from /tf_static.
    use ff3d::node::core::Input;
    let params = ff3d::params::Params::default();
    let (setup, scans) = demo_inputs();
    let rename = |f: &mut String| {
        if f == "camera_color_optical_frame" {
            *f = "cam_opt".into();
        }
    };
    let renamed = |image_named: bool| -> (Vec<Input>, Vec<[Input; 3]>) {
        let setup = setup
            .iter()
            .cloned()
            .map(|m| match m {
                Input::TfStatic(mut tf) => {
                    for t in &mut tf.transforms {
                        rename(&mut t.header.frame_id);
                        rename(&mut t.child_frame_id);
                    }
                    Input::TfStatic(tf)
                }
                Input::CameraInfo(mut info) => {
                    rename(&mut info.header.frame_id);
                    Input::CameraInfo(info)
                }
                other => other,
            })
            .collect();
        let scans = scans
            .iter()
            .cloned()
            .map(|[c, i, p]| {
                let Input::Image(mut img) = i else { panic!("image") };
                if image_named {
                    rename(&mut img.header.frame_id);
                } else {
                    img.header.frame_id.clear();
                }
                [c, Input::Image(img), p]
            })
            .collect();
        (setup, scans)
    };
    let feed = |(setup, scans): (Vec<Input>, Vec<[Input; 3]>)| {
        let mut stage = ff3d::node::core::InputStage::new(&params).unwrap();
        let mut out = Vec::new();
        for m in setup.into_iter().chain(scans.into_iter().flatten()) {
            out.extend(stage.push(m));
        }
        (stage, out)
    };
    let (_, original) = feed((setup.clone(), scans.clone()));
    assert_eq!(original.len(), 3);
    assert!(original.iter().all(|s| s.camera_frame == "camera_color_optical_frame" && !s.extrinsic_from_params));
    for image_named in [true, false] {
        let (stage, out) = feed(renamed(image_named));
        assert_eq!(out.len(), 3, "{:?}", stage.counters);
        for (s, o) in out.iter().zip(&original) {
            assert_eq!(s.camera_frame, "cam_opt");
            assert!(!s.extrinsic_from_params, "{:?}", stage.counters.extrinsic_from_params_reason);
            assert!((s.extrinsic.to_homogeneous() - o.extrinsic.to_homogeneous()).abs().max() < 1e-12);
        }
        if image_named {
            // The detections are published in it.
            let mut perception = ff3d::node::core::Perception::new(&params).unwrap();
            let result = perception.process(&out[0]).unwrap();
            assert_eq!(result.detections_frame, "cam_opt");
            let msgs = ff3d::node::convert::output_messages(&perception, &result);
            assert_eq!(msgs.detections.unwrap().header.frame_id, "cam_opt");
        }
        assert_eq!(stage.counters.camera_frame_mismatch, 0);
    }
    // The image renamed and CameraInfo not: the image's frame is used, and each scan counted
    // with the two frames named.
    let (_, renamed_scans) = renamed(true);
    let (stage, out) = feed((setup.clone(), renamed_scans));
    assert!(out.iter().all(|s| s.camera_frame == "cam_opt"));
    assert_eq!(stage.counters.camera_frame_mismatch, 3);
    assert_eq!(stage.counters.camera_frame_mismatch_frames.as_deref(), Some("image in 'cam_opt', CameraInfo in 'camera_color_optical_frame'"));

    // A pose in another frame than frames.base is refused, counted, and the scans go on
    // without it (in the camera frame, no map update).
    let in_odom: Vec<[Input; 3]> = scans
        .into_iter()
        .map(|[c, i, p]| {
            let Input::Pose(mut pose) = p else { panic!("pose") };
            pose.header.frame_id = "odom".into();
            [c, i, Input::Pose(pose)]
        })
        .collect();
    let (stage, out) = feed((setup, in_odom));
    assert!(out.iter().all(|s| s.pose.is_none()), "{:?}", stage.counters);
    assert_eq!(stage.counters.rejected.values().sum::<u64>(), 3, "{:?}", stage.counters.rejected);
    let reason = stage.counters.rejected.keys().next().unwrap();
    assert!(reason.starts_with("/camera_pose: pose is in frame 'odom', not frames.base 'base_link'"), "{reason}");
}

/// A cloud, image or pose stamped 0 (a driver before its clock syncs, sim time before /clock)
/// is skipped and counted; it must not pass for time going back, which would restart the
/// synchronizer and drop the scans around it.
#[test]
fn messages_stamped_zero_are_counted_and_do_not_restart_the_synchronizer() {
    use ff3d::node::core::{Input, UNSTAMPED};
    let params = ff3d::params::Params::default();
    let mut stage = ff3d::node::core::InputStage::new(&params).unwrap();
    let (setup, scans) = demo_inputs();
    let mut out = Vec::new();
    for m in setup {
        out.extend(stage.push(m));
    }
    let unstamped = |m: &Input| -> Input {
        let mut m = m.clone();
        match &mut m {
            Input::Cloud(c) => c.header.stamp = ff3d::msgs::Time { sec: 0, nanosec: 0 },
            Input::Image(i) => i.header.stamp = ff3d::msgs::Time { sec: 0, nanosec: 0 },
            Input::Pose(p) => p.header.stamp = ff3d::msgs::Time { sec: 0, nanosec: 0 },
            _ => unreachable!(),
        }
        m
    };
    for (k, scan) in scans.into_iter().enumerate() {
        if k == 1 {
            // Between the first and second scans, each input once without a time.
            for m in &scan {
                out.extend(stage.push(unstamped(m)));
            }
        }
        for m in scan {
            out.extend(stage.push(m));
        }
    }
    out.extend(stage.flush());
    assert_eq!(out.len(), 3, "every stamped scan is matched: {:?}", stage.counters);
    assert!(out.iter().all(|s| s.pose.is_some()));
    assert_eq!(stage.counters.time_resets, 0);
    for topic in ["/livox/lidar", "/camera/color/image_raw", "/camera_pose"] {
        assert_eq!(stage.counters.rejected.get(&format!("{topic}: {UNSTAMPED}")), Some(&1), "{topic}: {:?}", stage.counters.rejected);
    }
}
