//! Message codec: golden bytes, round trips, definitions, and hostile input.

mod common;

use ff3d::for_each_message_type;
use ff3d::msgs::definitions::{full_definition, parse_fields};
use ff3d::msgs::*;
use rand::Rng;

#[test]
fn golden_time() {
    let bytes = encode(&Time { sec: 1, nanosec: 2 });
    assert_eq!(bytes, [0, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0]);
}

#[test]
fn golden_header_string_has_length_with_nul() {
    let bytes = encode(&Header::new(Time { sec: 0x01020304, nanosec: 5 }, "map"));
    assert_eq!(bytes, [0, 1, 0, 0, 4, 3, 2, 1, 5, 0, 0, 0, 4, 0, 0, 0, b'm', b'a', b'p', 0]);
}

#[test]
fn golden_point_field_alignment() {
    let bytes = encode(&PointField::new("x", 8, PointField::FLOAT32, 1));
    #[rustfmt::skip]
    let expected = [
        0, 1, 0, 0,          // CDR_LE
        2, 0, 0, 0, b'x', 0, // "x" with NUL
        0, 0,                // pad to 4
        8, 0, 0, 0,          // offset
        7,                   // datatype
        0, 0, 0,             // pad to 4
        1, 0, 0, 0,          // count
    ];
    assert_eq!(bytes, expected);
}

#[test]
fn golden_pose_stamped_aligns_f64_to_8_after_header() {
    let msg = PoseStamped {
        header: Header::new(Time { sec: 7, nanosec: 0 }, "a"),
        pose: Pose { position: Point { x: 1.5, y: -2.0, z: 0.25 }, orientation: Quaternion::default() },
    };
    let bytes = encode(&msg);
    let mut expected = vec![0, 1, 0, 0, 7, 0, 0, 0, 0, 0, 0, 0, 2, 0, 0, 0, b'a', 0, 0, 0];
    for v in [1.5f64, -2.0, 0.25, 0.0, 0.0, 0.0, 1.0] {
        expected.extend_from_slice(&v.to_le_bytes());
    }
    assert_eq!(bytes.len(), 4 + 16 + 56);
    assert_eq!(bytes, expected);
}

#[test]
fn golden_point_cloud_data_is_a_byte_sequence() {
    let msg = PointCloud2 { header: Header::default(), height: 1, width: 1, data: vec![9, 8, 7], is_dense: true, ..Default::default() };
    let bytes = encode(&msg);
    #[rustfmt::skip]
    let expected = [
        0, 1, 0, 0,
        0, 0, 0, 0, 0, 0, 0, 0,  // stamp
        1, 0, 0, 0, 0,           // frame_id ""
        0, 0, 0,                 // pad
        1, 0, 0, 0,              // height
        1, 0, 0, 0,              // width
        0, 0, 0, 0,              // fields: empty sequence
        0,                       // is_bigendian
        0, 0, 0,                 // pad
        0, 0, 0, 0,              // point_step
        0, 0, 0, 0,              // row_step
        3, 0, 0, 0, 9, 8, 7,     // data
        1,                       // is_dense
    ];
    assert_eq!(bytes, expected);
}

#[test]
fn decodes_big_endian_payloads() {
    let be = [0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 2];
    assert_eq!(decode::<Time>(&be).unwrap(), Time { sec: 1, nanosec: 2 });
}

#[test]
fn rejects_unknown_encapsulation_short_and_trailing() {
    assert!(matches!(decode::<Time>(&[0, 2, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]), Err(CdrError::Encapsulation(2))));
    assert!(matches!(decode::<Time>(&[0, 1]), Err(CdrError::TooShort(2))));
    let mut long = encode(&Time { sec: 1, nanosec: 2 });
    long.extend_from_slice(&[0; 8]);
    assert!(matches!(decode::<Time>(&long), Err(CdrError::TrailingBytes { extra: 8, .. })));
}

#[test]
fn huge_sequence_length_is_an_error_not_an_allocation() {
    // A 100-byte PointCloud2 claiming 4 billion fields, then 4 billion data bytes.
    let mut bytes = encode(&PointCloud2::default());
    bytes.truncate(4 + 8 + 8 + 8); // header + stamp + frame_id + height/width
    bytes.extend_from_slice(&u32::MAX.to_le_bytes());
    bytes.resize(100, 0x41);
    assert!(decode::<PointCloud2>(&bytes).is_err());
    let mut bytes = encode(&Image::default());
    let n = bytes.len();
    bytes[n - 4..].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(decode::<Image>(&bytes).is_err());
    let mut bytes = encode(&MarkerArray { markers: vec![] });
    bytes[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(decode::<MarkerArray>(&bytes).is_err());
}

fn sample_header(i: u32) -> Header {
    Header::new(Time { sec: 1_700_000_000 + i as i32, nanosec: 123_456_789 }, "camera_color_optical_frame")
}

fn sample_pose() -> Pose {
    Pose { position: Point { x: 0.1, y: -0.2, z: 1.3 }, orientation: Quaternion { x: 0.0, y: 0.6, z: 0.0, w: 0.8 } }
}

fn sample_marker() -> Marker {
    Marker {
        header: sample_header(3),
        ns: "fruits".into(),
        id: 7,
        r#type: Marker::SPHERE,
        action: Marker::ADD,
        pose: sample_pose(),
        scale: Vector3 { x: 0.08, y: 0.08, z: 0.08 },
        color: ColorRGBA { r: 0.1, g: 0.9, b: 0.2, a: 0.8 },
        lifetime: Duration { sec: 1, nanosec: 500 },
        frame_locked: true,
        points: vec![Point { x: 1.0, y: 2.0, z: 3.0 }],
        colors: vec![ColorRGBA { r: 1.0, g: 0.0, b: 0.0, a: 1.0 }],
        texture_resource: "".into(),
        texture: CompressedImage { header: sample_header(4), format: "png".into(), data: vec![1, 2, 3] },
        uv_coordinates: vec![UVCoordinate { u: 0.5, v: 0.25 }],
        text: "apple 7".into(),
        mesh_resource: "package://ff3d/mesh.dae".into(),
        mesh_file: MeshFile { filename: "m.stl".into(), data: vec![0, 255] },
        mesh_use_embedded_materials: true,
    }
}

thread_local! {
    /// Every round-tripped sample also goes into one bag, so the interop check decodes
    /// every message type ff3d knows.
    static ALL_TYPES: std::cell::RefCell<Option<ff3d::bag::BagWriter>> = const { std::cell::RefCell::new(None) };
}

fn round_trip<T: RosMessage + PartialEq>(msg: T) {
    ALL_TYPES.with(|w| {
        if let Some(w) = w.borrow_mut().as_mut() {
            let topic = format!("/all/{}", T::type_name().replace('/', "_"));
            w.write(&topic, ff3d::bag::QosKind::Reliable, 1_000 + w.message_count(), &msg).unwrap();
        }
    });
    let bytes = encode(&msg);
    let back: T = decode(&bytes).unwrap_or_else(|e| panic!("{}: {e}", T::type_name()));
    assert_eq!(back, msg, "{}", T::type_name());
}

#[test]
fn round_trips_every_type_with_non_default_values() {
    let bag = common::test_bag_dir().join("all_types.mcap");
    ALL_TYPES.with(|w| *w.borrow_mut() = Some(ff3d::bag::BagWriter::create(&bag).unwrap()));
    round_trip(Time { sec: -3, nanosec: 999_999_999 });
    round_trip(Duration { sec: 5, nanosec: 1 });
    round_trip(sample_header(1));
    round_trip(ColorRGBA { r: 0.1, g: 0.2, b: 0.3, a: 0.4 });
    round_trip(PointField::new("intensity", 12, PointField::FLOAT32, 1));
    round_trip(PointCloud2 {
        header: sample_header(2),
        height: 2,
        width: 3,
        fields: vec![PointField::new("x", 0, 7, 1), PointField::new("rgb", 4, 7, 1)],
        is_bigendian: true,
        point_step: 8,
        row_step: 24,
        data: (0..48).collect(),
        is_dense: false,
    });
    round_trip(Image { header: sample_header(2), height: 2, width: 2, encoding: "bgr8".into(), is_bigendian: 1, step: 6, data: (0..12).collect() });
    round_trip(CompressedImage { header: sample_header(2), format: "jpeg".into(), data: vec![0xff, 0xd8] });
    round_trip(RegionOfInterest { x_offset: 1, y_offset: 2, height: 3, width: 4, do_rectify: true });
    round_trip(CameraInfo {
        header: sample_header(5),
        height: 720,
        width: 1280,
        distortion_model: "plumb_bob".into(),
        d: vec![0.1, -0.05, 0.001, 0.002, 0.0],
        k: [900.0, 0.0, 640.0, 0.0, 901.0, 360.0, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [900.0, 0.0, 640.0, 0.0, 0.0, 901.0, 360.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 1,
        binning_y: 2,
        roi: RegionOfInterest { x_offset: 1, y_offset: 2, height: 3, width: 4, do_rectify: false },
    });
    round_trip(Point { x: 1.0, y: 2.0, z: 3.0 });
    round_trip(Vector3 { x: -1.0, y: 0.5, z: 1e-9 });
    round_trip(Quaternion { x: 0.5, y: 0.5, z: 0.5, w: 0.5 });
    round_trip(sample_pose());
    round_trip(PoseStamped { header: sample_header(6), pose: sample_pose() });
    round_trip(Transform { translation: Vector3 { x: 0.1, y: 0.0, z: -0.1 }, rotation: Quaternion::default() });
    let ts = TransformStamped {
        header: sample_header(7),
        child_frame_id: "lidar_link".into(),
        transform: Transform { translation: Vector3 { x: 0.1, y: 0.2, z: 0.3 }, rotation: Quaternion { x: 0.0, y: 0.0, z: 0.6, w: 0.8 } },
    };
    round_trip(ts.clone());
    let mut cov = [0.0; 36];
    cov.iter_mut().enumerate().for_each(|(i, c)| *c = i as f64 * 0.5);
    let pwc = PoseWithCovariance { pose: sample_pose(), covariance: cov };
    round_trip(pwc);
    round_trip(TFMessage { transforms: vec![ts.clone(), ts] });
    let hyp = ObjectHypothesisWithPose { hypothesis: ObjectHypothesis { class_id: "apple".into(), score: 0.93 }, pose: pwc };
    round_trip(hyp.hypothesis.clone());
    round_trip(hyp.clone());
    let bbox = BoundingBox3D { center: sample_pose(), size: Vector3 { x: 0.08, y: 0.07, z: 0.09 } };
    round_trip(bbox);
    let det = Detection3D { header: sample_header(8), results: vec![hyp.clone(), hyp], bbox, id: "12".into() };
    round_trip(det.clone());
    round_trip(Detection3DArray { header: sample_header(9), detections: vec![det.clone(), det] });
    round_trip(UVCoordinate { u: 0.1, v: 0.9 });
    round_trip(MeshFile { filename: "a.stl".into(), data: vec![1, 2, 3, 4, 5] });
    round_trip(sample_marker());
    round_trip(MarkerArray { markers: vec![sample_marker(), Marker { action: Marker::DELETEALL, ..Default::default() }] });
    let fruit = Fruit {
        id: 3,
        class_id: "apple".into(),
        center: Point { x: 0.6, y: 0.1, z: 0.9 },
        diameter: 0.078,
        size: Vector3 { x: 0.078, y: 0.078, z: 0.078 },
        score: 0.97,
        occlusion: 0.35,
        observations: 2,
        num_points: 410,
        last_seen: Time { sec: 10, nanosec: 20 },
    };
    round_trip(fruit.clone());
    round_trip(FruitArray { header: sample_header(10), fruits: vec![fruit.clone(), fruit] });
    round_trip(NextBestView {
        header: sample_header(11),
        camera_pose: sample_pose(),
        information_gain_before: 3.2,
        information_gain_after: 5.9,
        fruit_ids: vec![1, 4, 9],
        occlusion_before: vec![0.9, 0.5, 0.7],
        occlusion_after: vec![0.1, 0.2, 0.05],
        reachable: true,
        joint_positions: [0.1, -1.2, 1.4, -0.3, 1.57, 0.0],
        iterations: 17,
    });
    let kv = KeyValue { key: "latency_ms".into(), value: "12.5".into() };
    round_trip(kv.clone());
    let status = DiagnosticStatus { level: DiagnosticStatus::WARN, name: "ff3d: detector".into(), message: "slow".into(), hardware_id: "ur5".into(), values: vec![kv.clone(), kv] };
    round_trip(status.clone());
    round_trip(DiagnosticArray { header: sample_header(12), status: vec![status] });
    let writer = ALL_TYPES.with(|w| w.borrow_mut().take()).unwrap();
    assert_eq!(writer.message_count(), 34);
    writer.finish().unwrap();
}

#[test]
fn every_type_has_a_definition_matching_its_struct_fields() {
    macro_rules! check {
        ($t:ident) => {{
            let def = full_definition(<$t>::PACKAGE, <$t>::NAME).expect(stringify!($t));
            let first_block = def.split(&"=".repeat(80)).next().unwrap();
            let fields: Vec<String> = parse_fields(<$t>::PACKAGE, first_block).into_iter().map(|f| f.name).collect();
            let json = serde_json::to_value(<$t>::default()).unwrap();
            let mut struct_fields: Vec<String> = json.as_object().unwrap().keys().cloned().collect();
            let mut sorted = fields.clone();
            sorted.sort();
            struct_fields.sort();
            assert_eq!(sorted, struct_fields, "{} fields", stringify!($t));
            // Every dependency appears once, as rosbag2 writes it.
            for line in def.lines().filter(|l| l.starts_with("MSG: ")) {
                assert_eq!(def.matches(&format!("{line}\n")).count(), 1, "{line} repeated in {}", stringify!($t));
            }
        }};
    }
    for_each_message_type!(check);
    let marker = full_definition("visualization_msgs", "Marker").unwrap();
    for dep in ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Pose", "sensor_msgs/CompressedImage", "visualization_msgs/MeshFile"] {
        assert!(marker.contains(&format!("{}\nMSG: {dep}\n", "=".repeat(80))), "Marker lacks {dep}");
    }
    assert!(known_type_names().contains(&"vision_msgs/msg/Detection3DArray".to_string()));
}

#[test]
fn random_and_mutated_bytes_never_panic_any_decoder() {
    let mut rng = common::rng(42);
    let samples: Vec<(String, Vec<u8>)> = vec![
        (Marker::type_name(), encode(&sample_marker())),
        (CameraInfo::type_name(), encode(&CameraInfo { d: vec![0.1; 5], ..Default::default() })),
        (PointCloud2::type_name(), encode(&PointCloud2 { fields: vec![PointField::new("x", 0, 7, 1)], data: vec![1; 16], ..Default::default() })),
        (TFMessage::type_name(), encode(&TFMessage { transforms: vec![TransformStamped::default()] })),
        (Detection3DArray::type_name(), encode(&Detection3DArray { detections: vec![Detection3D::default()], ..Default::default() })),
        (NextBestView::type_name(), encode(&NextBestView { fruit_ids: vec![1, 2], ..Default::default() })),
    ];
    let types = known_type_names();
    let mut errors = 0usize;
    for _ in 0..300 {
        let bytes = common::random_bytes(&mut rng, 160);
        for t in &types {
            errors += decode_to_json(t, &bytes).is_err() as usize;
        }
    }
    for (type_name, valid) in &samples {
        for _ in 0..2000 {
            let bytes = common::mutate(&mut rng, valid);
            let _ = decode_to_json(type_name, &bytes);
        }
        // Every truncation of a valid message is an error, never a panic.
        for cut in 0..valid.len().saturating_sub(3) {
            assert!(decode_to_json(type_name, &valid[..cut]).is_err(), "{type_name} cut at {cut} decoded");
        }
    }
    assert!(errors > 0);
    // Random payloads starting with a valid header still exercise the decoders.
    let mut bytes = vec![0, 1, 0, 0];
    bytes.extend((0..64).map(|_| rng.random::<u8>()));
    for t in &types {
        let _ = decode_to_json(t, &bytes);
    }
}
