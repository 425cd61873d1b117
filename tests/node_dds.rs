//! The node over real DDS. Every test re-runs itself inside a private network namespace
//! (`unshare -n`, loopback only, multicast routed to lo: DESIGN.md's network rule), so no
//! packet leaves the machine; the DDS part runs only there.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use ff3d::bag::BagReader;
use ff3d::msgs::*;
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{Context, ContextOptions, MessageTypeName, Name, NodeName, NodeOptions, QosProfile};

const BIN: &str = env!("CARGO_BIN_EXE_ff3d");
const ROOT: &str = env!("CARGO_MANIFEST_DIR");
const DEMO: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/bags/orchard_demo.mcap");

/// One DDS test at a time: the minute-long 10 Hz load test starves a test run beside it of
/// CPU, and a starved echo that matches the node late misses its first (volatile) message.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Inside the namespace: true (run the test body). Outside: re-runs this test there, asserts
/// it passed, and returns false.
fn in_private_netns(test: &str) -> bool {
    if std::env::var("FF3D_IN_NETNS").is_ok() {
        return true;
    }
    // A test that failed while holding the lock leaves it poisoned; the others still run.
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let exe = std::env::current_exe().unwrap();
    let script = "ip link set lo up && ip route add 224.0.0.0/4 dev lo && exec \"$0\" --exact \"$1\" --nocapture --test-threads 1";
    let out = Command::new("unshare").args(["-n", "sh", "-c", script]).arg(&exe).arg(test).env("FF3D_IN_NETNS", "1").output().expect("running unshare -n (util-linux)");
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{test} inside `unshare -n` failed (DDS tests need a private network namespace; run as root or with CAP_SYS_ADMIN):\n{text}");
    assert!(text.contains("1 passed"), "{test} did not run inside the namespace:\n{text}");
    eprintln!("{text}");
    false
}

fn ff3d(args: &[&str]) -> Command {
    let mut c = Command::new(BIN);
    // The tests' clients use the default service mapping, whatever this shell's ROS setup says.
    c.current_dir(ROOT).args(args).env_remove("RMW_IMPLEMENTATION");
    c
}

fn spawn_node(extra: &[&str]) -> Child {
    let mut args = vec!["node", "--ros-args"];
    args.extend_from_slice(extra);
    ff3d(&args).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().expect("ff3d node")
}

/// SIGINT, as a launch file stops a node; returns its stderr.
fn stop(mut child: Child) -> String {
    if child.try_wait().unwrap().is_none() {
        let _ = Command::new("kill").args(["-INT", &child.id().to_string()]).status();
    }
    // A node may detect its open window before it stops (detect.accumulate_scans).
    let deadline = Instant::now() + Duration::from_secs(30);
    while child.try_wait().unwrap().is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.kill();
    let out = child.wait_with_output().unwrap();
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn echo(topic: &str, type_name: &str, count: u32, timeout_s: u32) -> Child {
    ff3d(&["echo", topic, "--type", type_name, "--count", &count.to_string(), "--timeout", &timeout_s.to_string()]).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()
}

fn lines(child: Child) -> Vec<serde_json::Value> {
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "ff3d echo: {}", String::from_utf8_lossy(&out.stderr));
    BufReader::new(&out.stdout[..]).lines().map(|l| serde_json::from_str(&l.unwrap()).unwrap()).collect()
}

/// Centres of each detection of each Detection3DArray (JSON from echo or a bag's messages).
fn centres(msgs: &[serde_json::Value]) -> Vec<Vec<[f64; 3]>> {
    msgs.iter()
        .map(|m| {
            m["detections"].as_array().unwrap().iter().map(|d| {
                let p = &d["bbox"]["center"]["position"];
                [p["x"].as_f64().unwrap(), p["y"].as_f64().unwrap(), p["z"].as_f64().unwrap()]
            }).collect()
        })
        .collect()
}

#[test]
fn end_to_end_play_node_subscriber_matches_replay() {
    if !in_private_netns("end_to_end_play_node_subscriber_matches_replay") {
        return;
    }
    // What replay gives for the same bag.
    let replayed = std::env::temp_dir().join("ff3d_e2e_replay.mcap");
    let st = ff3d(&["replay", DEMO, "--out", replayed.to_str().unwrap(), "--outputs-only", "--json"]).stdout(Stdio::null()).status().unwrap();
    assert!(st.success());
    let reader = BagReader::open(&replayed).unwrap();
    let expected: Vec<serde_json::Value> =
        reader.messages(&["/ff3d/detections"]).unwrap().map(|m| serde_json::to_value(m.unwrap().decode::<Detection3DArray>().unwrap()).unwrap()).collect();
    assert_eq!(expected.len(), 3);

    // The node as launched, with the default parameters. Each scan's map output needs its
    // pose: over DDS a pose can come after its image (once it did in CI, and the synchronizer
    // let the scan go without it: 2 of 3 /ff3d/fruits); the sync now waits for it.
    let node = spawn_node(&[]);
    let dets = echo("/ff3d/detections", "vision_msgs/msg/Detection3DArray", 3, 60);
    let fruits = echo("/ff3d/fruits", "ff3d_msgs/msg/FruitArray", 3, 60);
    let markers = echo("/ff3d/markers", "visualization_msgs/msg/MarkerArray", 1, 60);
    let obstacle_markers = echo("/ff3d/obstacle_markers", "visualization_msgs/msg/MarkerArray", 1, 60);
    let goal = echo("/ff3d/nbv_goal", "geometry_msgs/msg/PoseStamped", 1, 60);
    // The node loads its weights and probes for a GPU before it subscribes; `play` publishes
    // volatile data, so give discovery time (under CI load too: 5 s once left an echo
    // unmatched at the first scan).
    std::thread::sleep(Duration::from_secs(10));
    let st = ff3d(&["play", DEMO]).stderr(Stdio::null()).status().unwrap();
    assert!(st.success());
    let (dets, fruits, markers, obstacle_markers, goal) = (lines(dets), lines(fruits), lines(markers), lines(obstacle_markers), lines(goal));
    let log = stop(node);
    assert_eq!(centres(&dets), centres(&expected), "detections over DDS differ from replay's\n{log}");
    assert_eq!(dets.iter().map(|d| d["header"]["stamp"].clone()).collect::<Vec<_>>(), expected.iter().map(|d| d["header"]["stamp"].clone()).collect::<Vec<_>>());
    assert!(!fruits.last().unwrap()["fruits"].as_array().unwrap().is_empty());
    assert_eq!(fruits.last().unwrap()["header"]["frame_id"], "base_link");
    let m = markers[0]["markers"].as_array().unwrap();
    assert_eq!(m[0]["action"], 3, "DELETEALL first");
    assert!(m.iter().any(|k| k["ns"] == "fruits") && m.iter().any(|k| k["ns"] == "nbv"));
    let o = obstacle_markers[0]["markers"].as_array().unwrap();
    assert_eq!(o[0]["action"], 3, "DELETEALL first");
    assert!(o.len() > 100 && o[1..].iter().all(|k| k["ns"] == "obstacles"), "{} obstacle markers", o.len());
    assert_eq!(goal[0]["header"]["frame_id"], "base_link");
    assert!(log.contains("node /ff3d on DDS domain"), "{log}");
}

/// What a driver offers: reliable, keep last 5 (matches the node's best-effort readers).
fn input_qos() -> QosProfile {
    QosProfile::subscription_default().history(History::KeepLast { depth: 5 }).reliability_reliable(WhenFull::Wait(Duration::from_secs(2)))
}

/// An in-test DDS peer publishing the node's inputs (ros2-client, not the ff3d binary).
struct Peer {
    _ctx: Context,
    node: ros2_client::Node,
}

impl Peer {
    fn new(name: &str) -> Peer {
        let ctx = Context::with_options(ContextOptions::new().domain_id(0)).unwrap();
        let node = ctx.new_node(NodeName::new("/", name).unwrap(), NodeOptions::new()).unwrap();
        Peer { _ctx: ctx, node }
    }
    fn publisher<T: RosMessage + serde::Serialize>(&mut self, topic: &str, qos: QosProfile) -> ros2_client::Publisher<T> {
        let t = self.node.create_topic(&Name::parse(topic).unwrap(), MessageTypeName::new(T::PACKAGE, T::NAME), &qos).unwrap();
        self.node.create_publisher(&t, Some(qos)).unwrap()
    }
    fn subscription<T: RosMessage + serde::de::DeserializeOwned + 'static>(&mut self, topic: &str) -> ros2_client::Subscription<T> {
        let qos = QosProfile::publisher_default().history(History::KeepLast { depth: 50 });
        let t = self.node.create_topic(&Name::parse(topic).unwrap(), MessageTypeName::new(T::PACKAGE, T::NAME), &qos).unwrap();
        self.node.create_subscription(&t, Some(qos)).unwrap()
    }
}

/// Publishers of the node's inputs, with a driver's QoS (tf_static transient local).
struct Sensors {
    cloud: ros2_client::Publisher<PointCloud2>,
    image: ros2_client::Publisher<Image>,
    info: ros2_client::Publisher<CameraInfo>,
    pose: ros2_client::Publisher<PoseStamped>,
    tf: ros2_client::Publisher<TFMessage>,
}

/// Gives the node time to discover the peer, then sends the camera's intrinsics and extrinsic
/// (the latched /tf_static) ahead of the scans.
fn discover_then_send_camera(info: &ros2_client::Publisher<CameraInfo>, tf: &ros2_client::Publisher<TFMessage>, d: &common::Demo) {
    std::thread::sleep(Duration::from_secs(3));
    info.publish(d.info.clone()).unwrap();
    tf.publish(d.tf.clone()).unwrap();
    std::thread::sleep(Duration::from_millis(500));
}

impl Sensors {
    fn new(peer: &mut Peer) -> Sensors {
        let qos = input_qos();
        let tfq = QosProfile::publisher_default().durability(Durability::TransientLocal).history(History::KeepLast { depth: 1 });
        Sensors {
            cloud: peer.publisher("/livox/lidar", qos.clone()),
            image: peer.publisher("/camera/color/image_raw", qos.clone()),
            info: peer.publisher("/camera/color/camera_info", qos.clone()),
            pose: peer.publisher("/camera_pose", qos),
            tf: peer.publisher("/tf_static", tfq),
        }
    }

    /// The demo's scan `i` restamped `t`: CameraInfo, pose, image, then the cloud.
    fn send_scan(&self, d: &common::Demo, i: usize, t: Time) {
        self.info.publish(d.info.clone()).unwrap();
        self.pose.publish(restamp(d.poses[i].clone(), |m| &mut m.header, t)).unwrap();
        self.image.publish(restamp(d.images[i].clone(), |m| &mut m.header, t)).unwrap();
        self.cloud.publish(restamp(d.clouds[i].clone(), |m| &mut m.header, t)).unwrap();
    }
}

fn restamp<T>(mut m: T, header: impl Fn(&mut T) -> &mut Header, t: Time) -> T {
    header(&mut m).stamp = t;
    m
}

/// Waits for the next message on `sub` for up to `timeout`.
fn next<T: 'static + serde::de::DeserializeOwned>(sub: &ros2_client::Subscription<T>, timeout: Duration) -> Option<T> {
    let until = Instant::now() + timeout;
    while Instant::now() < until {
        if let Ok(Some((m, _))) = sub.take() {
            return Some(m);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    None
}

/// A service call, sent again every 3 s for up to 30 s. Not `wait_for_service`: it waits for
/// a match event of the peer's spinner, and with the many endpoints of these tests that event
/// was sometimes never seen (one run in three hung); a request sent before the server matched
/// the client is lost (volatile), and the next one gets through.
fn call_service<Req: ros2_client::Message + Clone + 'static, Resp: ros2_client::Message + 'static>(client: &ros2_client::Client<Req, Resp>, request: Req, service: &str) -> Resp {
    smol::block_on(async {
        for _ in 0..10 {
            let attempt = async {
                let id = client.async_send_request(request.clone()).await.ok()?;
                client.async_receive_response(id).await.ok()
            };
            let timeout = async {
                smol::Timer::after(Duration::from_secs(3)).await;
                None
            };
            if let Some(response) = smol::future::or(attempt, timeout).await {
                return response;
            }
        }
        panic!("no answer from {service} within 30 s")
    })
}

fn diag_value(d: &DiagnosticArray, key: &str) -> Option<f64> {
    d.status.first()?.values.iter().find(|k| k.key == key)?.value.parse().ok()
}

#[test]
fn malformed_and_extreme_input_is_counted_and_the_next_good_scan_still_processed() {
    if !in_private_netns("malformed_and_extreme_input_is_counted_and_the_next_good_scan_still_processed") {
        return;
    }
    let d = common::demo();
    let node = spawn_node(&["-p", "node.diagnostics_period_s:=0.5", "-p", "node.queue_depth:=8", "-p", "sync.max_pending:=16"]);
    let mut peer = Peer::new("robustness_peer");
    let Sensors { cloud: p_cloud, image: p_image, info: p_info, pose: p_pose, tf: p_tf } = Sensors::new(&mut peer);
    let s_det = peer.subscription::<Detection3DArray>("/ff3d/detections");
    let s_diag = peer.subscription::<DiagnosticArray>("/diagnostics");
    std::thread::sleep(Duration::from_secs(3));

    let mut sec = 1_800_000_000;
    let scan = |cloud: PointCloud2, image: Image, pose: PoseStamped, sec: &mut i32| {
        *sec += 1;
        let t = Time { sec: *sec, nanosec: 0 };
        // A full send window is the reader's problem, not this test's: report and go on.
        if let Err(e) = p_pose.publish(restamp(pose, |m| &mut m.header, t)) {
            eprintln!("pose publish: {e:?}");
        }
        if let Err(e) = p_image.publish(restamp(image, |m| &mut m.header, t)) {
            eprintln!("image publish: {e:?}");
        }
        if let Err(e) = p_cloud.publish(restamp(cloud, |m| &mut m.header, t)) {
            eprintln!("cloud publish: {e:?}");
        }
        std::thread::sleep(Duration::from_millis(300));
    };
    // 1. A scan before any CameraInfo.
    scan(d.clouds[0].clone(), d.images[0].clone(), d.poses[0].clone(), &mut sec);
    p_info.publish(d.info.clone()).unwrap();
    p_tf.publish(d.tf.clone()).unwrap();
    std::thread::sleep(Duration::from_millis(500));
    // 2. A cloud whose data is shorter than width x point_step.
    let mut bad = d.clouds[0].clone();
    bad.data.truncate(bad.data.len() / 2);
    scan(bad, d.images[0].clone(), d.poses[0].clone(), &mut sec);
    // 3. An image in an encoding the node does not read, and one with too few bytes.
    let mut img = d.images[0].clone();
    img.encoding = "yuv422_yuy2_odd".into();
    scan(d.clouds[0].clone(), img, d.poses[0].clone(), &mut sec);
    let mut img = d.images[0].clone();
    img.data.truncate(100);
    scan(d.clouds[0].clone(), img, d.poses[0].clone(), &mut sec);
    // 4. An empty cloud.
    let mut empty = d.clouds[0].clone();
    empty.width = 0;
    empty.row_step = 0;
    empty.data.clear();
    scan(empty, d.images[0].clone(), d.poses[0].clone(), &mut sec);
    // 5. A pose with a non-unit quaternion.
    let mut pose = d.poses[0].clone();
    pose.pose.orientation.w *= 2.0;
    scan(d.clouds[0].clone(), d.images[0].clone(), pose, &mut sec);
    // 6. Time going backwards by an hour.
    sec -= 3600;
    scan(d.clouds[1].clone(), d.images[1].clone(), d.poses[1].clone(), &mut sec);
    sec += 7200;
    // 7. NaN returns, and a cloud 10^5 times as far (beyond the detector grid): counted.
    scan(common::edit_cloud_xyz(&d.clouds[1], |i, v| if i < 100 { f32::NAN } else { v }), d.images[1].clone(), d.poses[1].clone(), &mut sec);
    scan(common::edit_cloud_xyz(&d.clouds[1], |_, v| v * 1e5), d.images[1].clone(), d.poses[1].clone(), &mut sec);
    // 8. A 5-million-point cloud (80 MB): the demo cloud repeated. Over best-effort sensor QoS
    // it is ~1300 UDP fragments and RustDDS drops the sample when one is lost, so it may
    // never reach the node; when it does, it is thinned to detect.max_points (the replay
    // test checks that path). Either way the node must go on.
    let mut huge = d.clouds[0].clone();
    let reps = 5_000_000usize.div_ceil(huge.width as usize);
    huge.data = huge.data.repeat(reps);
    huge.width *= reps as u32;
    huge.row_step = huge.width * huge.point_step;
    scan(huge, d.images[0].clone(), d.poses[0].clone(), &mut sec);
    std::thread::sleep(Duration::from_secs(3));
    // Then one good scan must still come through (a slow machine may still be sending the
    // earlier scans' detections: those are passed over).
    scan(d.clouds[2].clone(), d.images[2].clone(), d.poses[2].clone(), &mut sec);
    let until = Instant::now() + Duration::from_secs(60);
    let good = std::iter::from_fn(|| next(&s_det, until.saturating_duration_since(Instant::now()))).find(|m| m.header.stamp.sec == sec).expect("the good scan after the bad ones gave no detections");
    assert!(!good.detections.is_empty());
    // Diagnostics count what was wrong.
    std::thread::sleep(Duration::from_secs(1));
    let mut last = None;
    while let Some(m) = next(&s_diag, Duration::from_millis(300)) {
        last = Some(m);
    }
    let diag = last.expect("diagnostics");
    let log = stop(node);
    let v = |k: &str| diag_value(&diag, k).unwrap_or_else(|| panic!("diagnostics lack {k}: {diag:?}"));
    assert!(v("malformed") >= 2.0, "malformed (no CameraInfo, bad quaternion): {diag:?}\n{log}");
    assert!(v("scans_failed") >= 3.0, "failed scans (short cloud, bad encoding, short image): {diag:?}\n{log}");
    assert!(v("time_resets") >= 1.0, "{diag:?}");
    assert_eq!(v("points_non_finite"), 100.0, "{diag:?}");
    assert!(v("points_outside_detector_grid") > 1000.0, "{diag:?}");
    eprintln!("5M-point cloud: thinned_clouds {} (0: lost in DDS transport)", v("thinned_clouds"));
    assert!(v("scans_processed") >= 3.0);
    assert!(log.contains("scan skipped"), "{log}");
}

#[test]
fn load_10hz_for_a_minute_stays_bounded() {
    if !in_private_netns("load_10hz_for_a_minute_stays_bounded") {
        return;
    }
    let seconds: u64 = std::env::var("FF3D_LOAD_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(60);
    let d = common::demo();
    let node = spawn_node(&["-p", "node.diagnostics_period_s:=1.0"]);
    let mut peer = Peer::new("load_peer");
    let Sensors { cloud: p_cloud, image: p_image, info: p_info, pose: p_pose, tf: p_tf } = Sensors::new(&mut peer);
    let s_det = peer.subscription::<Detection3DArray>("/ff3d/detections");
    let s_diag = peer.subscription::<DiagnosticArray>("/diagnostics");
    let s_markers = peer.subscription::<MarkerArray>("/ff3d/markers");
    std::thread::sleep(Duration::from_secs(3));
    p_tf.publish(d.tf.clone()).unwrap();
    let start = Instant::now();
    let (mut sent, mut received, mut markers, mut with_apples) = (0u64, 0u64, 0u64, 0u64);
    let mut rss: Vec<(f64, f64)> = Vec::new();
    let mut max_queue = 0.0f64;
    let mut last_diag: Option<DiagnosticArray> = None;
    let mut t_ns: u64 = 1_900_000_000_000_000_000;
    while start.elapsed() < Duration::from_secs(seconds) {
        let i = (sent % 3) as usize;
        t_ns += 100_000_000;
        let t = Time::from_nanos(t_ns);
        if sent % 10 == 0 {
            p_info.publish(d.info.clone()).unwrap();
        }
        p_pose.publish(restamp(d.poses[i].clone(), |m| &mut m.header, t)).unwrap();
        p_image.publish(restamp(d.images[i].clone(), |m| &mut m.header, t)).unwrap();
        p_cloud.publish(restamp(d.clouds[i].clone(), |m| &mut m.header, t)).unwrap();
        sent += 1;
        while let Ok(Some((m, _))) = s_det.take() {
            assert!(m.detections.iter().all(|d| d.bbox.size.x > 0.0 && d.results.len() == 1 && d.header.frame_id == "camera_color_optical_frame"));
            received += 1;
            with_apples += u64::from(!m.detections.is_empty());
        }
        while let Ok(Some((m, _))) = s_markers.take() {
            assert_eq!(m.markers[0].action, Marker::DELETEALL);
            markers += 1;
        }
        while let Ok(Some((m, _))) = s_diag.take() {
            if let Some(kb) = diag_value(&m, "resident_kb") {
                rss.push((start.elapsed().as_secs_f64(), kb));
            }
            max_queue = max_queue.max(diag_value(&m, "queue_max_depth").unwrap_or(0.0));
            last_diag = Some(m);
        }
        let next = Duration::from_millis(100 * sent);
        if let Some(w) = next.checked_sub(start.elapsed()) {
            std::thread::sleep(w);
        }
    }
    let log = stop(node);
    let figures: Vec<String> = last_diag.iter().flat_map(|d| d.status[0].values.iter().map(|k| format!("{}={}", k.key, k.value))).collect();
    eprintln!("load: sent {sent} scans in {seconds} s, {received} detection messages ({with_apples} with apples), {markers} marker arrays, queue max {max_queue}; last diagnostics: {}", figures.join(" "));
    eprintln!("load: resident kB over time: {rss:?}");
    // How many scans the node gets through depends on the machine and its load (a test
    // asserts no timings): it must keep answering and publish every scan it processed.
    let processed = last_diag.as_ref().and_then(|d| diag_value(d, "scans_processed")).unwrap_or(0.0);
    assert!(received >= 5, "too few outputs ({received}) at 10 Hz input\n{log}");
    assert!(received as f64 + 3.0 >= processed, "{processed} scans processed but {received} detection messages received\n{log}");
    assert!(with_apples * 2 >= received, "most outputs should hold detections ({with_apples} of {received})");
    assert!(max_queue <= 2.0, "the latest-wins queue grew past its depth: {max_queue}");
    // Memory: after the first third the map has settled; the rest must not keep growing. The
    // resident size swings by 200 MB or more from one diagnostics sample to the next (each
    // scan's buffers), so compare the medians of the first and the last sixth of the run
    // after that, not two single samples (a single sample on a swing failed in CI).
    let s = seconds as f64;
    let median_kb = |from: f64, to: f64| {
        let mut v: Vec<f64> = rss.iter().filter(|(t, _)| *t >= from && *t <= to).map(|r| r.1).collect();
        assert!(v.len() >= 3, "too few diagnostics between {from} and {to} s: {rss:?}");
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (first, last) = (median_kb(s / 3.0, s / 2.0), median_kb(s * 5.0 / 6.0, s + 1.0));
    assert!(last < first * 1.25 + 20_000.0, "resident memory's median grew from {first} kB to {last} kB\n{log}");
}

/// `ros2 param list` and `describe`: every parameter is declared, with its description and
/// whether it is read at start (read only); `set_parameters_atomically` is checked as a whole.
#[test]
fn every_parameter_is_declared_described_and_set_atomically_on_the_parameter_services() {
    if !in_private_netns("every_parameter_is_declared_described_and_set_atomically_on_the_parameter_services") {
        return;
    }
    use ros2_client::parameters::raw;
    use ros2_client::rcl_interfaces::{
        DescribeParametersRequest, DescribeParametersResponse, GetParametersRequest, GetParametersResponse, ListParametersRequest, ListParametersResponse, SetParametersAtomicallyResponse,
        SetParametersRequest,
    };
    use ros2_client::{ParameterValue as RosValue, ServiceMapping, ServiceTypeName};
    let node = spawn_node(&["-p", "detect.score_threshold:=0.2"]);
    let mut peer = Peer::new("param_client");
    let qos = QosProfile::publisher_default().history(History::KeepLast { depth: 1 });
    macro_rules! client {
        ($req:ty, $resp:ty, $service:literal, $type:literal) => {
            peer.node.create_client::<$req, $resp>(ServiceMapping::Enhanced, &Name::new("/ff3d", $service).unwrap(), &ServiceTypeName::new("rcl_interfaces", $type), qos.clone(), qos.clone()).unwrap()
        };
    }
    let list = client!(ListParametersRequest, ListParametersResponse, "list_parameters", "ListParameters");
    let describe = client!(DescribeParametersRequest, DescribeParametersResponse, "describe_parameters", "DescribeParameters");
    let atomic = client!(SetParametersRequest, SetParametersAtomicallyResponse, "set_parameters_atomically", "SetParametersAtomically");
    let get = client!(GetParametersRequest, GetParametersResponse, "get_parameters", "GetParameters");

    // `ros2 param list` asks this service.
    let names = call_service(&list, ListParametersRequest { prefixes: vec![], depth: 0 }, "/ff3d/list_parameters").result.names;
    let entries = ff3d::params::Params::default().entries();
    for e in &entries {
        assert!(names.contains(&e.name), "{} is not declared; the node lists {names:?}", e.name);
    }
    let nbv = call_service(&list, ListParametersRequest { prefixes: vec!["nbv".into()], depth: 2 }, "/ff3d/list_parameters").result;
    assert_eq!(nbv.names.len(), entries.iter().filter(|e| e.name.starts_with("nbv.")).count(), "{nbv:?}");
    assert_eq!(nbv.prefixes, ["nbv"]);

    // `ros2 param describe`: the description and whether it can be set while running.
    let request = DescribeParametersRequest { names: entries.iter().map(|e| e.name.clone()).collect() };
    let described = call_service(&describe, request, "/ff3d/describe_parameters").values;
    assert_eq!(described.len(), entries.len());
    for (e, d) in entries.iter().zip(&described) {
        assert_eq!((&d.name, d.description.as_str()), (&e.name, e.description));
        assert_eq!(d.read_only, !ff3d::params::applies_while_running(&e.name), "{}", e.name);
        assert_ne!(d.r#type, raw::ParameterType::NOT_SET, "{}", e.name);
        // A closed range in the descriptor (`ros2 param describe`'s min and max), by type.
        let range = ff3d::params::closed_range(&e.name);
        let float_range: Vec<(f64, f64)> = d.floating_point_range.iter().map(|r| (r.from_value, r.to_value)).collect();
        let int_range: Vec<(f64, f64)> = d.integer_range.iter().map(|r| (r.from_value as f64, r.to_value as f64)).collect();
        match &e.value {
            ff3d::params::ParamValue::Double(_) => assert_eq!((float_range, int_range.is_empty()), (range.into_iter().collect(), true), "{}", e.name),
            ff3d::params::ParamValue::Integer(_) => assert_eq!((int_range, float_range.is_empty()), (range.into_iter().collect(), true), "{}", e.name),
            _ => assert!(float_range.is_empty() && int_range.is_empty(), "{}", e.name),
        }
    }
    let score = described.iter().find(|d| d.name == "detect.score_threshold").unwrap();
    assert_eq!((score.floating_point_range[0].from_value, score.floating_point_range[0].to_value), (0.0, 1.0));
    let unknown = DescribeParametersRequest { names: vec!["detect.score_threshold".into(), "no.such_parameter".into()] };
    assert!(call_service(&describe, unknown, "/ff3d/describe_parameters").values.is_empty(), "rclcpp describes nothing when a name is not declared");

    // A minimum above today's maximum is valid only with the new maximum: set together, in
    // that order, both are made; with a start-only change in the request, nothing is.
    let parameter = |name: &str, value: RosValue| raw::Parameter { name: name.into(), value: value.into() };
    let reach = |min: f64, max: f64| vec![parameter("nbv.reach_min_m", RosValue::Double(min)), parameter("nbv.reach_max_m", RosValue::Double(max))];
    let values = |names: &[&str]| -> Vec<RosValue> {
        let request = GetParametersRequest { names: names.iter().map(|n| n.to_string()).collect() };
        call_service(&get, request, "/ff3d/get_parameters").values.into_iter().map(RosValue::from).collect()
    };
    assert!(values(&["detect.score_threshold", "no.such_parameter"]).is_empty(), "rclcpp gets nothing when a name is not declared");
    let ok = call_service(&atomic, SetParametersRequest { parameter: reach(0.85, 0.9) }, "/ff3d/set_parameters_atomically").result;
    assert!(ok.successful, "{ok:?}");
    assert_eq!(values(&["nbv.reach_min_m", "nbv.reach_max_m"]), [RosValue::Double(0.85), RosValue::Double(0.9)]);
    let mut mixed = reach(0.3, 0.8);
    mixed.push(parameter("topics.lidar", RosValue::String("/other/points".into())));
    let refused = call_service(&atomic, SetParametersRequest { parameter: mixed }, "/ff3d/set_parameters_atomically").result;
    assert!(!refused.successful && refused.reason.contains("read at start") && refused.reason.contains("nothing set"), "{refused:?}");
    assert_eq!(values(&["nbv.reach_min_m", "nbv.reach_max_m", "topics.lidar"]), [RosValue::Double(0.85), RosValue::Double(0.9), RosValue::String("/livox/lidar".into())]);
    let log = stop(node);
    assert!(log.contains("parameters set, applied from the next scan: nbv.reach_min_m = 0.85, nbv.reach_max_m = 0.9"), "{log}");
    eprintln!("{} parameters listed and described by /ff3d", names.len());
}

/// `ros2 param set`: the parameters the pipeline applies while running take effect from the
/// next scan; the others, and values that are invalid as a whole, are refused with the reason
/// and leave the node as it was.
#[test]
fn parameters_set_while_running_apply_from_the_next_scan() {
    if !in_private_netns("parameters_set_while_running_apply_from_the_next_scan") {
        return;
    }
    use ros2_client::parameters::raw;
    use ros2_client::rcl_interfaces::{GetParametersRequest, GetParametersResponse, SetParametersRequest, SetParametersResponse};
    use ros2_client::{ParameterValue as RosValue, ServiceMapping, ServiceTypeName};
    let d = common::demo();
    let node = spawn_node(&["-p", "detect.grid_shifts:=1", "-p", "refine.enabled:=false"]);
    let mut peer = Peer::new("param_setter");
    let sensors = Sensors::new(&mut peer);
    let s_det = peer.subscription::<Detection3DArray>("/ff3d/detections");
    let qos = QosProfile::publisher_default().history(History::KeepLast { depth: 1 });
    let set_client = peer
        .node
        .create_client::<SetParametersRequest, SetParametersResponse>(ServiceMapping::Enhanced, &Name::new("/ff3d", "set_parameters").unwrap(), &ServiceTypeName::new("rcl_interfaces", "SetParameters"), qos.clone(), qos.clone())
        .unwrap();
    let get_client = peer
        .node
        .create_client::<GetParametersRequest, GetParametersResponse>(ServiceMapping::Enhanced, &Name::new("/ff3d", "get_parameters").unwrap(), &ServiceTypeName::new("rcl_interfaces", "GetParameters"), qos.clone(), qos)
        .unwrap();
    let set = |name: &str, value: RosValue| {
        let request = SetParametersRequest { parameter: vec![raw::Parameter { name: name.into(), value: value.into() }] };
        call_service(&set_client, request, "/ff3d/set_parameters").results.remove(0)
    };
    let get = |names: &[&str]| -> Vec<RosValue> {
        let request = GetParametersRequest { names: names.iter().map(|n| n.to_string()).collect() };
        call_service(&get_client, request, "/ff3d/get_parameters").values.into_iter().map(RosValue::from).collect()
    };
    // The services answer once the node has subscribed; then give discovery a moment.
    assert_eq!(get(&["detect.score_threshold"]), [RosValue::Double(0.2)]);
    std::thread::sleep(Duration::from_secs(2));
    sensors.tf.publish(d.tf.clone()).unwrap();
    let mut sec = 1_800_000_000;
    let mut scan = |i: usize| {
        sec += 1;
        let t = Time { sec, nanosec: 0 };
        sensors.send_scan(&d, i, t);
        let dets = next(&s_det, Duration::from_secs(60)).expect("no detections for the scan within 60 s");
        assert_eq!(dets.header.stamp, t);
        dets.detections.len()
    };
    let before = scan(0);
    assert!(before > 0, "the demo's first scan gave no detection");

    // Start-only parameters, and a value the whole rejects (the reach's minimum above its
    // maximum), are refused with the reason; nothing changes.
    let refused = set("topics.lidar", RosValue::String("/other/points".into()));
    assert!(!refused.successful && refused.reason.contains("read at start"), "{refused:?}");
    let refused = set("nbv.reach_min_m", RosValue::Double(2.0));
    assert!(!refused.successful && refused.reason.contains("nbv.reach"), "{refused:?}");
    let refused = set("detect.score_threshold", RosValue::Double(1.5));
    assert!(!refused.successful && refused.reason.contains("detect.score_threshold"), "{refused:?}");
    assert_eq!(get(&["topics.lidar", "nbv.reach_min_m", "detect.score_threshold"]), [RosValue::String("/livox/lidar".into()), RosValue::Double(0.3), RosValue::Double(0.2)]);
    assert_eq!(scan(0), before, "a refused set changed the detections");

    // A score threshold above every score: the next scan gives no detection; back to the
    // default, the same scan gives what it gave at first.
    let ok = set("detect.score_threshold", RosValue::Double(0.99));
    assert!(ok.successful, "{ok:?}");
    assert_eq!(get(&["detect.score_threshold"]), [RosValue::Double(0.99)]);
    assert_eq!(scan(0), 0, "detections above a 0.99 score threshold");
    assert!(set("detect.score_threshold", RosValue::Double(0.2)).successful);
    assert_eq!(scan(0), before);
    let log = stop(node);
    assert!(log.contains("parameters set, applied from the next scan: detect.score_threshold = 0.99"), "{log}");
}

/// `use_sim_time`, which a launch file with `use_sim_time` passes to every node, is taken
/// (it was an unknown parameter), and the node's clock then follows `/clock`: the diagnostics
/// are stamped with its time.
#[test]
fn use_sim_time_stamps_the_diagnostics_with_clock() {
    if !in_private_netns("use_sim_time_stamps_the_diagnostics_with_clock") {
        return;
    }
    let node = spawn_node(&["-p", "use_sim_time:=true", "-p", "node.diagnostics_period_s:=0.2"]);
    let mut peer = Peer::new("clock_peer");
    let qos = QosProfile::publisher_default().history(History::KeepLast { depth: 1 });
    let topic = peer.node.create_topic(&Name::parse("/clock").unwrap(), MessageTypeName::new("rosgraph_msgs", "Clock"), &qos).unwrap();
    // rosgraph_msgs/Clock is one builtin_interfaces/Time.
    let clock: ros2_client::Publisher<Time> = peer.node.create_publisher(&topic, Some(qos)).unwrap();
    let s_diag = peer.subscription::<DiagnosticArray>("/diagnostics");
    let sim = Time { sec: 1234, nanosec: 500_000_000 };
    let mut stamps = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while Instant::now() < deadline && !stamps.contains(&sim) {
        clock.publish(sim).unwrap();
        while let Ok(Some((d, _))) = s_diag.take() {
            stamps.push(d.header.stamp);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let log = stop(node);
    assert!(stamps.contains(&sim), "no diagnostics stamped with /clock's {sim:?}; stamps {stamps:?}\n{log}");
    // Before the first /clock a simulated clock reads 0; never the system's time.
    assert!(stamps.iter().all(|t| *t == sim || t.sec == 0), "{stamps:?}");
}

/// `--log-level` filters the node's console lines (rcl's flag, which a launch file passes as
/// `ros_arguments`), and they carry its logger's name; the same lines go out on `/rosout`
/// (`tests/interop/dds_peer.py` checks them with a Cyclone DDS reader that joins late).
#[test]
fn log_level_filters_the_nodes_lines() {
    if !in_private_netns("log_level_filters_the_nodes_lines") {
        return;
    }
    let mut peer = Peer::new("log_reader");
    // rcl's rosout QoS, as rqt_console subscribes.
    let qos = QosProfile::publisher_default().durability(Durability::TransientLocal).history(History::KeepLast { depth: 1000 });
    let topic = peer.node.create_topic(&Name::parse("/rosout").unwrap(), MessageTypeName::new("rcl_interfaces", "Log"), &qos).unwrap();
    let rosout = peer.node.create_subscription::<Log>(&topic, Some(qos)).unwrap();
    // In a namespace (launch_params/ff3d.yaml names the node `ff3d`, so it keeps its name).
    let rename = ["-r", "__ns:=/left"];
    let start = |extra: &[&str], rmw: &str| ff3d(&[&["node", "--ros-args"][..], &rename, extra].concat()).env("RMW_IMPLEMENTATION", rmw).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().expect("ff3d node");
    // The node's /rosout lines until `done` (taken while it runs: a reader forgets a writer's
    // samples once the writer is gone).
    let take_until = |lines: &mut Vec<Log>, done: &mut dyn FnMut(&[Log]) -> bool| {
        let until = Instant::now() + Duration::from_secs(40);
        while !done(lines) && Instant::now() < until {
            match rosout.take() {
                Ok(Some((l, _))) if l.name == "left.ff3d" => lines.push(l),
                Ok(Some(_)) => {}
                _ => std::thread::sleep(Duration::from_millis(5)),
            }
        }
    };
    let interrupt = |node: &Child| {
        let _ = Command::new("kill").args(["-INT", &node.id().to_string()]).status();
    };

    // A relative input name resolves under the namespace, a remapped one to its target.
    let mut node = start(&["--log-level", "warn", "--log-level", "left.ff3d:=info", "-p", "topics.lidar:=livox/lidar", "-r", "/camera/color/image_raw:=/cam/image"], "");
    let mut lines = Vec::new();
    take_until(&mut lines, &mut |l| l.iter().any(|l| l.msg.starts_with("node /left/ff3d on DDS domain")));
    // A console that joins now still gets the start-up line (transient local, as rcl keeps it).
    let late = ff3d(&["echo", "/rosout", "--type", "rcl_interfaces/msg/Log", "--transient-local", "--count", "1", "--timeout", "20"]).output().unwrap();
    let late = String::from_utf8_lossy(&late.stdout).into_owned();
    interrupt(&node);
    take_until(&mut lines, &mut |_| node.try_wait().unwrap().is_some());
    let log = stop(node);
    assert!(log.contains("[INFO] [left.ff3d]: node /left/ff3d on DDS domain"), "{log}");
    assert!(log.contains("subscribed to /left/livox/lidar, /cam/image, /camera/color/camera_info, /camera_pose, /tf_static"), "{log}");
    assert!(log.contains("[INFO] [left.ff3d]: stopped after 0 scans"), "{log}");
    let started = lines.iter().find(|l| l.msg.starts_with("node /left/ff3d on DDS domain")).unwrap_or_else(|| panic!("no start-up line on /rosout: {lines:?}\n{log}"));
    assert!(started.level == Log::INFO && started.file.ends_with("ros.rs") && started.line > 0, "{started:?}");
    assert!(lines.iter().any(|l| l.level == Log::INFO && l.msg.starts_with("stopped after 0 scans")), "no shutdown line on /rosout: {lines:?}");
    for l in &lines {
        let level = [(Log::INFO, "INFO"), (Log::WARN, "WARN"), (Log::ERROR, "ERROR")].iter().find(|(c, _)| *c == l.level).map(|(_, n)| *n).unwrap_or("?");
        assert!(log.contains(&format!("[{level}] [left.ff3d]: {}", l.msg)), "/rosout line not on the console: {l:?}\n{log}");
        // The system clock's time (rcl's logging stamps), not 0.
        assert!(l.stamp.sec > 1_600_000_000, "{l:?}");
    }
    assert!(late.contains("node /left/ff3d on DDS domain") && late.contains("\"level\":20"), "a late transient-local echo of /rosout got {late:?}");

    // At warn (with a warning to give: an RMW that is not DDS): no info, on neither output.
    let mut node = start(&["--log-level", "warn"], "rmw_zenoh_cpp");
    let mut lines = Vec::new();
    take_until(&mut lines, &mut |l| l.iter().any(|l| l.level == Log::WARN));
    interrupt(&node);
    take_until(&mut lines, &mut |_| node.try_wait().unwrap().is_some());
    let log = stop(node);
    assert!(!log.contains("[INFO]") && !log.contains("error") && log.contains("[WARN] [left.ff3d]: RMW_IMPLEMENTATION=rmw_zenoh_cpp"), "{log}");
    assert!(lines.iter().any(|l| l.level == Log::WARN && l.msg.starts_with("RMW_IMPLEMENTATION=rmw_zenoh_cpp")), "no warning on /rosout: {lines:?}");
    assert!(lines.iter().all(|l| l.level >= Log::WARN), "info on /rosout at --log-level warn: {lines:?}");

    // `--disable-rosout-logs` (rcl's flag): the console only.
    let mut node = start(&["--disable-rosout-logs"], "");
    let mut lines = Vec::new();
    let up = Instant::now() + Duration::from_secs(5);
    take_until(&mut lines, &mut |_| Instant::now() > up);
    interrupt(&node);
    take_until(&mut lines, &mut |_| node.try_wait().unwrap().is_some());
    let log = stop(node);
    assert!(log.contains("[INFO] [left.ff3d]: stopped after 0 scans") && lines.is_empty(), "{lines:?}\n{log}");
}

/// With `detect.accumulate_scans` the last view's scans are not held back: three scans from
/// one pose wait in a window of ten, detected once no scan has come for
/// `detect.window_timeout_s`, the same as the pipeline in-process gives at its flush. With a
/// long timeout the window is detected at shutdown instead, and the node says so.
#[test]
fn an_open_window_is_detected_when_scans_stop_and_at_shutdown() {
    if !in_private_netns("an_open_window_is_detected_when_scans_stop_and_at_shutdown") {
        return;
    }
    use ff3d::node::core::{Input, InputStage, Perception};
    let d = common::demo();
    // The same scan three times, one pose: one window, not full.
    let stamps: Vec<Time> = (1..=3).map(|k| Time { sec: 1_800_000_000 + k, nanosec: 0 }).collect();
    let scan = |t: Time| {
        (
            restamp(d.poses[0].clone(), |m| &mut m.header, t),
            restamp(d.images[0].clone(), |m| &mut m.header, t),
            restamp(d.clouds[0].clone(), |m| &mut m.header, t),
        )
    };

    // What the pipeline gives for them in-process, with the node's parameters.
    let mut params = ff3d::params::Params::default();
    params.detect.accumulate_scans = 10;
    params.detect.window_timeout_s = 2.0;
    params.detect.grid_shifts = 1;
    params.refine.enabled = false;
    let mut inputs = InputStage::new(&params).unwrap();
    let mut perception = Perception::new(&params).unwrap();
    let mut scans = inputs.push(Input::CameraInfo(d.info.clone()));
    scans.extend(inputs.push(Input::TfStatic(d.tf.clone())));
    for t in &stamps {
        let (pose, image, cloud) = scan(*t);
        scans.extend(inputs.push(Input::CameraInfo(d.info.clone())));
        scans.extend(inputs.push(Input::Pose(pose)));
        scans.extend(inputs.push(Input::Image(image)));
        scans.extend(inputs.push(Input::Cloud(cloud)));
    }
    scans.extend(inputs.flush());
    assert_eq!(scans.len(), 3);
    for s in &scans {
        assert_eq!(perception.process(s).unwrap().detected_scans, 0, "a window of ten is not full after three scans");
    }
    let flushed = perception.flush().expect("an open window").unwrap();
    assert_eq!(flushed.detected_scans, 3);
    let expected = serde_json::to_value(ff3d::node::convert::output_messages(&perception, &flushed).detections.expect("detections of the window")).unwrap();
    assert!(!expected["detections"].as_array().unwrap().is_empty());

    // Runs the node with `timeout` (s), sends it the three scans one second apart (CameraInfo
    // with each, as a camera driver does), and returns the node, what it published on
    // /ff3d/detections within `wait` of the last scan (and 2 s after the first of them), and
    // the most scans its diagnostics said were waiting in the window.
    let run = |timeout: &str, wait: Duration| {
        let node = spawn_node(&["-p", "detect.accumulate_scans:=10", "-p", &format!("detect.window_timeout_s:={timeout}"), "-p", "detect.grid_shifts:=1", "-p", "refine.enabled:=false", "-p", "node.diagnostics_period_s:=0.25"]);
        let mut peer = Peer::new("window_peer");
        let Sensors { cloud: p_cloud, image: p_image, info: p_info, pose: p_pose, tf: p_tf } = Sensors::new(&mut peer);
        let s_det = peer.subscription::<Detection3DArray>("/ff3d/detections");
        let s_diag = peer.subscription::<DiagnosticArray>("/diagnostics");
        discover_then_send_camera(&p_info, &p_tf, &d);
        let mut dets = Vec::new();
        let mut awaiting = 0.0f64;
        let mut watch = |mut until: Instant, dets: &mut Vec<serde_json::Value>| {
            while Instant::now() < until {
                if let Ok(Some((m, _))) = s_det.take() {
                    dets.push(serde_json::to_value(m).unwrap());
                    until = until.min(Instant::now() + Duration::from_secs(2));
                }
                if let Ok(Some((m, _))) = s_diag.take() {
                    awaiting = awaiting.max(diag_value(&m, "scans_awaiting_detection").unwrap_or(0.0));
                }
                std::thread::sleep(Duration::from_millis(5));
            }
        };
        for t in &stamps {
            let (pose, image, cloud) = scan(*t);
            p_info.publish(d.info.clone()).unwrap();
            p_pose.publish(pose).unwrap();
            p_image.publish(image).unwrap();
            p_cloud.publish(cloud).unwrap();
            watch(Instant::now() + Duration::from_secs(1), &mut dets);
        }
        watch(Instant::now() + wait, &mut dets);
        (node, dets, awaiting)
    };

    // Scans a second apart join (timeout 2 s); two seconds after the last the node detects them.
    let (node, dets, awaiting) = run("2.0", Duration::from_secs(60));
    let log = stop(node);
    assert_eq!(awaiting, 3.0, "three scans waited in the window\n{log}");
    assert_eq!(dets.len(), 1, "one Detection3DArray for the window\n{log}");
    assert_eq!(dets[0], expected, "the node's window detections differ from the pipeline's flush\n{log}");
    let stamp = &dets[0]["header"]["stamp"];
    assert_eq!(stamp["sec"].as_i64(), Some(stamps[2].sec as i64), "stamped with the window's last scan");
    assert!(log.contains("at shutdown 0 scans of the open window detected"), "{log}");

    // With a timeout longer than the test, nothing is detected until SIGINT, which detects the
    // window. (Whether a reader gets what a node publishes as it leaves is up to DDS: an echo
    // in its own process mostly did, this test's peer mostly did not; it is not checked.)
    let (node, dets, awaiting) = run("600", Duration::from_secs(4));
    let log = stop(node);
    assert_eq!(awaiting, 3.0, "three scans waited in the window\n{log}");
    assert!(dets.is_empty(), "detections before the window was full or idle: {dets:?}");
    assert!(log.contains("at shutdown 3 scans of the open window detected"), "{log}");

    // Scans that fail (an image encoding the node cannot read) coming at 20 Hz after the
    // window's three keep the queue busy; they do not join the window, so it is still
    // detected once idle for its timeout, not held while they come.
    let node = spawn_node(&["-p", "detect.accumulate_scans:=10", "-p", "detect.window_timeout_s:=1.0", "-p", "detect.grid_shifts:=1", "-p", "refine.enabled:=false"]);
    let mut peer = Peer::new("window_fail_peer");
    let Sensors { cloud: p_cloud, image: p_image, info: p_info, pose: p_pose, tf: p_tf } = Sensors::new(&mut peer);
    let s_det = peer.subscription::<Detection3DArray>("/ff3d/detections");
    discover_then_send_camera(&p_info, &p_tf, &d);
    let mut dets = Vec::new();
    let send = |t: Time, bad: bool| {
        let (pose, mut image, cloud) = scan(t);
        if bad {
            image.encoding = "yuv422_yuy2_unknown".into();
        }
        p_info.publish(d.info.clone()).unwrap();
        p_pose.publish(pose).unwrap();
        p_image.publish(image).unwrap();
        p_cloud.publish(cloud).unwrap();
    };
    for t in &stamps {
        send(*t, false);
        std::thread::sleep(Duration::from_millis(300));
    }
    let start = Instant::now();
    let mut k = 0u32;
    while start.elapsed() < Duration::from_secs(20) && dets.is_empty() {
        k += 1;
        send(Time { sec: stamps[2].sec + (k / 20) as i32, nanosec: (k % 20) * 50_000_000 + 1 }, true);
        while let Ok(Some((m, _))) = s_det.take() {
            dets.push(serde_json::to_value(m).unwrap());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let held = start.elapsed();
    let log = stop(node);
    assert_eq!(dets.len(), 1, "the window's detections while failing scans came ({k} sent over {held:?})\n{log}");
    assert_eq!(dets[0], expected, "{log}");
    assert!(log.contains("scan skipped"), "the failing scans were logged\n{log}");
}

/// `topics.image_transport: compressed`: the node subscribes to sensor_msgs/CompressedImage on
/// `<image>/compressed`, as image_transport's compressed subscriber does. A PNG of the demo's
/// image gives the raw image's detections; one that does not decode is counted, and the next
/// good scan is still detected.
#[test]
fn compressed_images_over_dds_give_the_raw_images_detections() {
    if !in_private_netns("compressed_images_over_dds_give_the_raw_images_detections") {
        return;
    }
    use ff3d::node::core::{Input, InputStage, Perception};
    let d = common::demo();
    let t = Time { sec: 1_800_000_000, nanosec: 0 };
    let (pose, image, cloud) = (restamp(d.poses[0].clone(), |m| &mut m.header, t), restamp(d.images[0].clone(), |m| &mut m.header, t), restamp(d.clouds[0].clone(), |m| &mut m.header, t));

    // The raw image's detections in process, with the node's parameters.
    let mut params = ff3d::params::Params::default();
    params.detect.grid_shifts = 1;
    params.refine.enabled = false;
    let mut inputs = InputStage::new(&params).unwrap();
    let mut scans = inputs.push(Input::CameraInfo(d.info.clone()));
    scans.extend(inputs.push(Input::TfStatic(d.tf.clone())));
    scans.extend(inputs.push(Input::Pose(pose.clone())));
    scans.extend(inputs.push(Input::Image(image.clone())));
    scans.extend(inputs.push(Input::Cloud(cloud.clone())));
    scans.extend(inputs.flush());
    let mut perception = Perception::new(&params).unwrap();
    let out = perception.process(&scans[0]).unwrap();
    let expected = serde_json::to_value(ff3d::node::convert::output_messages(&perception, &out).detections.unwrap()).unwrap();
    assert!(!expected["detections"].as_array().unwrap().is_empty());

    let node = spawn_node(&["-p", "topics.image_transport:=compressed", "-p", "detect.grid_shifts:=1", "-p", "refine.enabled:=false", "-p", "node.diagnostics_period_s:=0.25"]);
    let mut peer = Peer::new("compressed_camera");
    let Sensors { cloud: p_cloud, info: p_info, pose: p_pose, tf: p_tf, .. } = Sensors::new(&mut peer);
    let p_png = peer.publisher::<CompressedImage>("/camera/color/image_raw/compressed", input_qos());
    let s_det = peer.subscription::<Detection3DArray>("/ff3d/detections");
    let s_diag = peer.subscription::<DiagnosticArray>("/diagnostics");
    discover_then_send_camera(&p_info, &p_tf, &d);
    let send = |png: CompressedImage, t: Time| {
        p_pose.publish(restamp(pose.clone(), |m| &mut m.header, t)).unwrap();
        p_png.publish(restamp(png, |m| &mut m.header, t)).unwrap();
        p_cloud.publish(restamp(cloud.clone(), |m| &mut m.header, t)).unwrap();
    };
    // First a PNG cut short, then the whole one.
    let png = common::png_compressed(&image);
    let mut cut = png.clone();
    cut.data.truncate(cut.data.len() / 2);
    send(cut, Time { sec: t.sec - 1, nanosec: 0 });
    std::thread::sleep(Duration::from_millis(500));
    send(png, t);
    let got = next(&s_det, Duration::from_secs(60)).expect("no detections from the compressed image within 60 s");
    assert_eq!(serde_json::to_value(&got).unwrap(), expected, "detections from the PNG differ from the raw image's");
    let mut failed = 0.0f64;
    let until = Instant::now() + Duration::from_secs(3);
    while Instant::now() < until {
        if let Ok(Some((m, _))) = s_diag.take() {
            failed = failed.max(diag_value(&m, "scans_failed").unwrap_or(0.0));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let log = stop(node);
    assert_eq!(failed, 1.0, "the cut PNG is not counted as a failed scan\n{log}");
    assert!(log.contains("/camera/color/image_raw/compressed: compressed image (rgb8; png compressed bgr8) does not decode"), "{log}");
    assert!(log.contains("subscribed to /livox/lidar, /camera/color/image_raw/compressed"), "{log}");
}

#[test]
fn play_counts_what_it_cannot_publish_and_fails_on_a_damaged_bag() {
    if !in_private_netns("play_counts_what_it_cannot_publish_and_fails_on_a_damaged_bag") {
        return;
    }
    let dir = common::scratch_dir("play-counts");
    // One good /tf_static, one that does not decode, two of a type ff3d does not know.
    let odd = dir.join("odd.mcap");
    let mut w = ff3d::bag::BagWriter::create(&odd).unwrap();
    let tf = BagReader::open(DEMO).unwrap().messages(&["/tf_static"]).unwrap().next().unwrap().unwrap();
    w.copy(&tf).unwrap();
    let garbage = w.add_topic("/tf_static", &tf.channel.type_name, &tf.channel.definition, "").unwrap();
    w.write_raw(garbage, tf.log_time_ns + 1, tf.log_time_ns + 1, &[0, 1, 0, 0, 9]).unwrap();
    let unknown = w.add_topic("/gripper/state", "gripper_msgs/msg/State", "", "").unwrap();
    for k in 0..2 {
        w.write_raw(unknown, tf.log_time_ns + 2 + k, tf.log_time_ns + 2 + k, &[0, 1, 0, 0]).unwrap();
    }
    w.finish().unwrap();
    let o = ff3d(&["play", odd.to_str().unwrap(), "--rate", "100"]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("published 1 messages"), "{err}");
    assert!(err.contains("not published: 2 x /gripper/state (gripper_msgs/msg/State): unknown type"), "{err}");
    assert!(err.lines().any(|l| l.starts_with("not published: 1 x /tf_static: ")), "{err}");

    // A bag cut mid-chunk: what comes before the damage is published, and the exit status says so.
    let bytes = std::fs::read(DEMO).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let o = ff3d(&["play", cut.to_str().unwrap(), "--rate", "100"]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(err.contains("input bag is damaged"), "{err}");
    let published: u64 = err.lines().find_map(|l| l.strip_prefix("published ")?.split(' ').next()?.parse().ok()).expect("a published count");
    assert!(published > 0, "{err}");

    // --loop over a bag with nothing to play ends (it spun at full speed, deaf to Ctrl-C).
    let empty = dir.join("empty.mcap");
    ff3d::bag::BagWriter::create(&empty).unwrap().finish().unwrap();
    let mut child = ff3d(&["play", empty.to_str().unwrap(), "--loop"]).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    while child.try_wait().unwrap().is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    let ended = child.try_wait().unwrap().is_some();
    if !ended {
        let _ = child.kill();
    }
    let err = String::from_utf8_lossy(&child.wait_with_output().unwrap().stderr).to_string();
    assert!(ended && err.contains("no message to play") && err.contains("published 0 messages"), "{err}");

    // A --topic the bag lacks is an error naming the bag's topics, not a silent no-op.
    let o = ff3d(&["play", DEMO, "--topic", "/livox/lidar", "--topic", "/nope"]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("no topic /nope (--topic)") && err.contains("/livox/lidar"), "{err}");
}

/// std_srvs/srv/Trigger, written out here from its definition (`---` splits an empty request,
/// which rosidl gives one placeholder byte, from `bool success` and `string message`).
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
struct TriggerRequest {
    structure_needs_at_least_one_member: u8,
}
impl ros2_client::Message for TriggerRequest {}
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
struct TriggerResponse {
    success: bool,
    message: String,
}
impl ros2_client::Message for TriggerResponse {}

#[test]
fn reset_map_forgets_the_fruits_and_ids_keep_counting() {
    if !in_private_netns("reset_map_forgets_the_fruits_and_ids_keep_counting") {
        return;
    }
    use ros2_client::{ServiceMapping, ServiceTypeName};
    let d = common::demo();
    let node = spawn_node(&["-p", "detect.grid_shifts:=1", "-p", "refine.enabled:=false"]);
    let mut peer = Peer::new("map_resetter");
    let sensors = Sensors::new(&mut peer);
    let s_det = peer.subscription::<Detection3DArray>("/ff3d/detections");
    let s_fruits = peer.subscription::<FruitArray>("/ff3d/fruits");
    let s_diag = peer.subscription::<DiagnosticArray>("/diagnostics");
    // The map's size in the first diagnostics after `scans` scans were processed.
    let map_size = |scans: f64| -> [f64; 3] {
        let until = Instant::now() + Duration::from_secs(10);
        while Instant::now() < until {
            if let Some(d) = next(&s_diag, Duration::from_secs(2)).filter(|d| diag_value(d, "scans_processed") == Some(scans)) {
                return ["map_fruits", "map_candidates", "obstacle_gaussians"].map(|k| diag_value(&d, k).unwrap_or_else(|| panic!("no {k} in {d:?}")));
            }
        }
        panic!("no diagnostics after {scans} scans")
    };
    let qos = QosProfile::publisher_default().history(History::KeepLast { depth: 1 });
    let reset = peer
        .node
        .create_client::<TriggerRequest, TriggerResponse>(ServiceMapping::Enhanced, &Name::new("/ff3d", "reset_map").unwrap(), &ServiceTypeName::new("std_srvs", "Trigger"), qos.clone(), qos)
        .unwrap();
    let mut sec = 1_800_000_000;
    let mut scan = |i: usize| -> FruitArray {
        sec += 1;
        let t = Time { sec, nanosec: 0 };
        sensors.send_scan(&d, i, t);
        let dets = next(&s_det, Duration::from_secs(60)).expect("no detections for the scan within 60 s");
        assert_eq!(dets.header.stamp, t);
        next(&s_fruits, Duration::from_secs(30)).expect("no fruits for the scan")
    };
    // A first reset (of an empty map) once the service answers; then discovery a moment.
    assert!(call_service(&reset, TriggerRequest::default(), "/ff3d/reset_map").success);
    std::thread::sleep(Duration::from_secs(2));
    sensors.tf.publish(d.tf.clone()).unwrap();
    let mut before = scan(0);
    for i in 1..3 {
        before = scan(i);
    }
    assert!(before.fruits.iter().any(|f| f.observations >= 2), "three views see some apple twice: {:?}", before.fruits);
    let last_id = before.fruits.iter().map(|f| f.id).max().unwrap();
    // A display that subscribes now (transient local) gets the obstacle set the scans left.
    let latched = QosProfile::publisher_default().durability(Durability::TransientLocal).history(History::KeepLast { depth: 1 });
    let topic = peer.node.create_topic(&Name::parse("/ff3d/obstacle_markers").unwrap(), MessageTypeName::new("visualization_msgs", "MarkerArray"), &latched).unwrap();
    let late: ros2_client::Subscription<MarkerArray> = peer.node.create_subscription(&topic, Some(latched)).unwrap();
    let shown = next(&late, Duration::from_secs(10)).expect("a late subscriber gets the last obstacle markers");
    assert!(shown.markers.len() > 1000 && shown.markers[0].action == Marker::DELETEALL, "{} markers", shown.markers.len());
    let [fruits, _, gaussians] = map_size(3.0);
    assert!(fruits == before.fruits.len() as f64 && gaussians > 1000.0, "diagnostics: {fruits} fruits, {gaussians} Gaussians");

    let answer = call_service(&reset, TriggerRequest::default(), "/ff3d/reset_map");
    assert!(answer.success && answer.message.contains("cleared"), "{answer:?}");
    // The reset shows in the diagnostics before any scan comes.
    let cleared = (0..10).filter_map(|_| next(&s_diag, Duration::from_secs(2))).find(|d| diag_value(d, "map_fruits") == Some(0.0) && diag_value(d, "obstacle_gaussians") == Some(0.0));
    assert!(cleared.is_some_and(|d| diag_value(&d, "map_resets") == Some(2.0)), "no diagnostics of the cleared map");
    let after = scan(0);
    assert!(!after.fruits.is_empty());
    assert!(after.fruits.iter().all(|f| f.observations == 1 && f.id > last_id), "a fresh map of one scan, new ids: {:?}", after.fruits);
    let [fruits_after, _, gaussians_after] = map_size(4.0);
    assert!(fruits_after == after.fruits.len() as f64 && gaussians_after < gaussians, "after the reset and a scan: {fruits_after} fruits, {gaussians_after} Gaussians");
    let log = stop(node);
    assert!(log.contains("map reset (~/reset_map)"), "{log}");
}

#[test]
fn echo_counts_the_messages_that_do_not_decode_as_the_type_given() {
    if !in_private_netns("echo_counts_the_messages_that_do_not_decode_as_the_type_given") {
        return;
    }
    // A publisher of another layout under the type name echo is asked for (a version mismatch).
    let mut peer = Peer::new("wrong_layout");
    let qos = QosProfile::publisher_default().history(History::KeepLast { depth: 10 });
    let t = peer.node.create_topic(&Name::parse("/ff3d/fruits").unwrap(), MessageTypeName::new("ff3d_msgs", "FruitArray"), &qos).unwrap();
    let wrong: ros2_client::Publisher<u8> = peer.node.create_publisher(&t, Some(qos)).unwrap();
    let echo = ff3d(&["echo", "/ff3d/fruits", "--type", "ff3d_msgs/msg/FruitArray", "--count", "1", "--timeout", "8"]).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let until = Instant::now() + Duration::from_secs(7);
    while Instant::now() < until {
        let _ = wrong.publish(7u8);
        std::thread::sleep(Duration::from_millis(200));
    }
    let out = echo.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && out.stdout.is_empty(), "{err}");
    let counted: u64 = err.split("of 1 messages within 8 s; ").nth(1).and_then(|r| r.split(' ').next()?.parse().ok()).unwrap_or_else(|| panic!("no count of undecodable messages: {err}"));
    assert!(counted > 0 && err.contains("did not decode as ff3d_msgs/msg/FruitArray"), "{err}");
}
