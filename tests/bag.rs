//! MCAP bags: rosbag2 conventions, log-time order, topic filters, damaged files.

mod common;

use ff3d::bag::{BagReader, BagWriter, QosKind, ReadOrder};
use ff3d::msgs::*;

fn write_sample(path: &std::path::Path, n: u32) {
    let mut w = BagWriter::create(path).unwrap();
    // Deliberately out of log-time order: the reader must sort by log time.
    for i in (0..n).rev() {
        let t = 1_000_000_000 + i as u64 * 10_000_000;
        w.write("/a", QosKind::Reliable, t, &PoseStamped { header: Header::new(Time::from_nanos(t), "base_link"), ..Default::default() }).unwrap();
        w.write("/b", QosKind::SensorData, t + 1, &Image { width: 4, height: 1, step: 12, encoding: "rgb8".into(), data: vec![i as u8; 12], ..Default::default() }).unwrap();
    }
    w.write("/tf_static", QosKind::Latched, 500, &TFMessage::default()).unwrap();
    w.finish().unwrap();
}

#[test]
fn writes_rosbag2_conventions_and_reads_in_log_time_order() {
    let path = common::test_bag_dir().join("sample_poses_images.mcap");
    write_sample(&path, 50);
    let reader = BagReader::open(&path).unwrap();
    assert_eq!(reader.order().0, ReadOrder::LogTime);
    let channels = reader.channels();
    assert_eq!(channels.iter().map(|c| c.topic.as_str()).collect::<Vec<_>>(), ["/a", "/b", "/tf_static"]);
    for c in &channels {
        assert_eq!(c.schema_encoding, "ros2msg");
        assert_eq!(c.message_encoding, "cdr");
        assert!(c.type_name.contains("/msg/"));
        assert!(c.metadata["offered_qos_profiles"].starts_with("- history: 1\n"));
    }
    let tf = channels.iter().find(|c| c.topic == "/tf_static").unwrap();
    assert!(tf.metadata["offered_qos_profiles"].contains("durability: 1"), "tf_static is transient local");
    assert!(tf.definition.contains("MSG: geometry_msgs/TransformStamped"));

    let msgs: Vec<_> = reader.messages(&[]).unwrap().map(Result::unwrap).collect();
    assert_eq!(msgs.len(), 101);
    assert!(msgs.windows(2).all(|w| w[0].log_time_ns <= w[1].log_time_ns));
    assert_eq!(msgs[0].topic(), "/tf_static");
    let img: Image = msgs[2].decode().unwrap();
    assert_eq!(img.data, vec![0u8; 12]);
    assert!(msgs[1].decode::<Image>().is_err(), "wrong type is an error");

    let only_b: Vec<_> = reader.messages(&["/b"]).unwrap().map(Result::unwrap).collect();
    assert_eq!(only_b.len(), 50);
    assert!(only_b.iter().all(|m| m.topic() == "/b"));
    // A topic the bag lacks yields nothing (mcap's indexed reader, given no channel it has,
    // reads them all).
    assert_eq!(reader.messages(&["/none"]).unwrap().count(), 0);
    assert_eq!(reader.messages(&["/b", "/none"]).unwrap().count(), 50);
}

#[test]
fn bytes_on_disk_are_the_encoded_message() {
    let path = common::test_bag_dir().join("sample_marker.mcap");
    let marker = Marker { ns: "n".into(), id: 3, r#type: Marker::SPHERE, text: "hi".into(), ..Default::default() };
    let mut w = BagWriter::create(&path).unwrap();
    w.write("/ff3d/markers", QosKind::Reliable, 1, &MarkerArray { markers: vec![marker.clone()] }).unwrap();
    w.finish().unwrap();
    let reader = BagReader::open(&path).unwrap();
    let m = reader.messages(&[]).unwrap().next().unwrap().unwrap();
    assert_eq!(m.data, encode(&MarkerArray { markers: vec![marker] }));
}

#[test]
fn truncated_bag_yields_the_messages_before_the_damage_then_an_error() {
    let dir = common::scratch_dir("bag-truncated");
    let path = dir.join("full.mcap");
    // Many small chunks: one large message per chunk-sized write.
    let mut w = BagWriter::create(&path).unwrap();
    for i in 0..20u64 {
        let img = Image { width: 1024, height: 512, step: 3072, encoding: "rgb8".into(), data: (0..3072 * 512).map(|j| (j as u64 * 7 + i) as u8).collect(), ..Default::default() };
        w.write("/img", QosKind::SensorData, 1000 + i, &img).unwrap();
    }
    w.finish().unwrap();
    let full = std::fs::read(&path).unwrap();
    for fraction in [0.3, 0.55, 0.8, 0.97] {
        let cut = (full.len() as f64 * fraction) as usize;
        let p = dir.join(format!("cut_{cut}.mcap"));
        std::fs::write(&p, &full[..cut]).unwrap();
        let reader = BagReader::open(&p).unwrap();
        assert_eq!(reader.order().0, ReadOrder::FileRecovery);
        let mut ok = 0;
        let mut err = None;
        for m in reader.messages(&[]).unwrap() {
            match m {
                Ok(m) => {
                    let img: Image = m.decode().unwrap();
                    assert_eq!(m.log_time_ns, 1000 + ok, "messages in order, none skipped");
                    assert_eq!(img.data[1], (7 + ok) as u8);
                    ok += 1;
                }
                Err(e) => err = Some(e.to_string()),
            }
        }
        match err {
            Some(err) => assert!(err.contains(&format!("after {ok} message(s)")), "{err}"),
            // Cut inside the summary section: every message is intact, only the index is lost.
            None => assert_eq!(ok, 20, "cut at {fraction} lost messages without an error"),
        }
        assert!(ok >= (20.0 * fraction) as u64 - 2, "only {ok} messages recovered at {fraction}");
    }
}

#[test]
fn random_corruption_never_panics() {
    let dir = common::scratch_dir("bag-fuzz");
    let path = dir.join("base.mcap");
    write_sample(&path, 8);
    let valid = std::fs::read(&path).unwrap();
    let mut rng = common::rng(7);
    let mut opened = 0;
    for i in 0..300 {
        let bytes = if i % 10 == 0 { common::random_bytes(&mut rng, 400) } else { common::mutate(&mut rng, &valid) };
        let p = dir.join("mutated.mcap");
        std::fs::write(&p, &bytes).unwrap();
        let Ok(reader) = BagReader::open(&p) else { continue };
        opened += 1;
        let _ = reader.channels();
        let messages: Vec<_> = match reader.messages(&[]) {
            Ok(it) => it.take(1000).collect(),
            Err(_) => continue,
        };
        for m in messages.into_iter().flatten() {
            let _ = decode_to_json(&m.channel.type_name, &m.data);
        }
    }
    assert!(opened > 100);
}

#[test]
fn not_an_mcap_is_a_clear_error() {
    let dir = common::scratch_dir("bag-bad");
    let p = dir.join("x.mcap");
    std::fs::write(&p, b"this is not a bag").unwrap();
    let err = BagReader::open(&p).err().unwrap().to_string();
    assert!(err.contains("x.mcap") && err.contains("not a readable MCAP"), "{err}");
    assert!(BagReader::open(dir.join("missing.mcap")).is_err());
}

#[test]
fn a_second_type_on_a_topic_is_refused_not_written() {
    // One MCAP channel has one schema: a message of another type on it would be decoded with
    // the wrong definition by every reader.
    let path = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("two_types_one_topic.mcap");
    let mut w = BagWriter::create(&path).unwrap();
    w.write("/a", QosKind::Reliable, 1, &PoseStamped::default()).unwrap();
    let e = w.write("/a", QosKind::Reliable, 2, &TFMessage::default()).unwrap_err();
    assert!(e.to_string().contains("/a") && e.to_string().contains("tf2_msgs/msg/TFMessage") && e.to_string().contains("geometry_msgs/msg/PoseStamped"), "{e}");
    w.write("/a", QosKind::Reliable, 3, &PoseStamped::default()).unwrap();
    w.finish().unwrap();
    assert_eq!(BagReader::open(&path).unwrap().messages(&[]).unwrap().count(), 2);
}

#[test]
fn a_copy_keeps_each_channels_schema_and_encodings_and_ff3ds_own_definitions() {
    // What a robot's bag can hold beside ROS 2 msg schemas: a type defined in IDL, another
    // version of a message ff3d also writes, a JSON channel without a schema. A copy must
    // keep each as recorded, and ff3d's own topic its own definition.
    let dir = common::scratch_dir("bag-copy-schemas");
    let input = dir.join("in.mcap");
    let older = "# an older Detection3DArray\nstd_msgs/Header header\n";
    {
        let mut w = mcap::WriteOptions::new().profile("ros2").create(std::io::BufWriter::new(std::fs::File::create(&input).unwrap())).unwrap();
        let idl = w.add_schema("pkg/msg/Thing", "ros2idl", b"module pkg { module msg { struct Thing { int32 a; }; }; };").unwrap();
        let old = w.add_schema("vision_msgs/msg/Detection3DArray", "ros2msg", older.as_bytes()).unwrap();
        let meta = std::collections::BTreeMap::new();
        let channels = [w.add_channel(idl, "/thing", "cdr", &meta).unwrap(), w.add_channel(old, "/other/detections", "cdr", &meta).unwrap(), w.add_channel(0, "/status_json", "json", &meta).unwrap()];
        for (k, ch) in channels.into_iter().enumerate() {
            let header = mcap::records::MessageHeader { channel_id: ch, sequence: 0, log_time: 10 + k as u64, publish_time: 10 + k as u64 };
            w.write_to_known_channel(&header, &[0, 1, 0, 0, 7, 0, 0, 0]).unwrap();
        }
        w.finish().unwrap();
    }
    let out = dir.join("out.mcap");
    let mut w = BagWriter::create(&out).unwrap();
    for m in BagReader::open(&input).unwrap().messages(&[]).unwrap() {
        w.copy(&m.unwrap()).unwrap();
    }
    w.write("/ff3d/detections", QosKind::Reliable, 20, &Detection3DArray::default()).unwrap();
    w.finish().unwrap();

    let bytes = std::fs::read(&out).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let channel = |topic: &str| summary.channels.values().find(|c| c.topic == topic).unwrap().clone();
    let schema = |topic: &str| channel(topic).schema.as_ref().map(|s| (s.name.clone(), s.encoding.clone(), String::from_utf8(s.data.to_vec()).unwrap()));
    assert_eq!(schema("/thing").map(|s| (s.0, s.1)), Some(("pkg/msg/Thing".into(), "ros2idl".into())));
    assert_eq!(schema("/other/detections").unwrap().2, older);
    assert_eq!(schema("/ff3d/detections").unwrap().2, Detection3DArray::definition(), "ff3d's topic carries its own definition");
    assert!(schema("/status_json").is_none() && channel("/status_json").message_encoding == "json");
    // The copies' payloads are the recorded bytes.
    let copied: Vec<Vec<u8>> = BagReader::open(&out).unwrap().messages(&["/thing", "/other/detections", "/status_json"]).unwrap().map(|m| m.unwrap().data.to_vec()).collect();
    assert_eq!(copied, vec![vec![0u8, 1, 0, 0, 7, 0, 0, 0]; 3]);
}
