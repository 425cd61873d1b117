//! The ROS 2 command-line arguments a launch file passes to `ff3d node`.

use ff3d::node::ros::{logger_name, parse_ros_args, LogLevel, Logging};

fn args(s: &str) -> Vec<String> {
    s.split_whitespace().map(String::from).collect()
}

/// rcl's switches of the log outputs: /rosout and the console on by default, the last of a pair
/// wins; the log file's switch (ff3d writes none) is accepted.
#[test]
fn log_outputs_are_switched_as_rcl_does() {
    let on = Logging { level: LogLevel::Info, rosout: true, console: true };
    assert_eq!(parse_ros_args(&[]).unwrap().logging("ff3d"), on);
    let r = parse_ros_args(&args("--ros-args --disable-rosout-logs --disable-stdout-logs --disable-external-lib-logs --log-level warn")).unwrap();
    assert_eq!(r.logging("ff3d"), Logging { level: LogLevel::Warn, rosout: false, console: false });
    let r = parse_ros_args(&args("--ros-args --disable-rosout-logs --enable-rosout-logs --disable-stdout-logs --enable-stdout-logs --enable-external-lib-logs")).unwrap();
    assert_eq!(r.logging("ff3d"), on);
    assert!(parse_ros_args(&args("--disable-rosout-logs")).is_err(), "accepted before --ros-args");
}

#[test]
fn launch_file_arguments_are_understood() {
    let r = parse_ros_args(&args("--ros-args --params-file /tmp/a.yaml -p detect.score_threshold:=0.2 --param node.queue_depth:=3 -r __node:=picker -r __ns:=/left -r /livox/lidar:=/lidar/points --log-level info --")).unwrap();
    assert_eq!(r.params_files, vec![std::path::PathBuf::from("/tmp/a.yaml")]);
    assert_eq!(r.overrides, vec!["detect.score_threshold:=0.2".to_string(), "node.queue_depth:=3".to_string()]);
    assert_eq!(r.node_name.as_deref(), Some("picker"));
    assert_eq!(r.namespace.as_deref(), Some("/left"));
    assert_eq!(r.remaps, vec![("/livox/lidar".to_string(), "/lidar/points".to_string())]);
    assert_eq!(r.log_levels, vec![(None, LogLevel::Info)]);
    assert_eq!(parse_ros_args(&[]).unwrap(), Default::default());
    for bad in ["stray", "--ros-args -p novalue", "--ros-args -r nomap", "--ros-args -p", "--ros-args --log-level loud", "--ros-args --log-level left.picker:=verbose", "--ros-args --log-level :=warn", "--ros-args --log-level"] {
        assert!(parse_ros_args(&args(bad)).is_err(), "{bad} was accepted");
    }
}

/// rcl's `--log-level LEVEL` and `--log-level logger:=LEVEL`: the node's own logger is named
/// by its namespace and name, a named level beats the default, a later one an earlier one.
#[test]
fn log_levels_apply_to_the_nodes_logger() {
    let r = parse_ros_args(&args("--ros-args --log-level WARN --log-level left.picker:=debug --log-level rcl:=error --log-level Fatal")).unwrap();
    assert_eq!(r.log_level("left.picker"), LogLevel::Debug);
    assert_eq!(r.log_level("ff3d"), LogLevel::Fatal);
    assert_eq!(parse_ros_args(&args("--ros-args --log-level unset")).unwrap().log_level("ff3d"), LogLevel::Info);
    assert_eq!(parse_ros_args(&[]).unwrap().log_level("ff3d"), LogLevel::Info);
    let mut p = ff3d::params::Params::default();
    assert_eq!(logger_name(&p), "ff3d");
    p.node.name = "picker".into();
    p.node.namespace = "/left/arm".into();
    assert_eq!(logger_name(&p), "left.arm.picker");
}

#[test]
fn output_topics_resolve_against_the_node_name_and_namespace() {
    let mut p = ff3d::params::Params::default();
    assert_eq!(p.resolve_topic("~/detections"), "/ff3d/detections");
    assert_eq!(p.resolve_topic("/diagnostics"), "/diagnostics");
    p.node.name = "picker".into();
    p.node.namespace = "/left".into();
    assert_eq!(p.resolve_topic("~/detections"), "/left/picker/detections");
    assert_eq!(p.resolve_topic("points"), "/left/points");
}

#[test]
fn input_topics_resolve_as_the_node_subscribes_them() {
    let mut p = ff3d::params::Params::default();
    let t = p.input_topics();
    assert_eq!((t.lidar.as_str(), t.image.as_str(), t.tf_static.as_str()), ("/livox/lidar", "/camera/color/image_raw", "/tf_static"));
    p.node.namespace = "/left".into();
    (p.topics.lidar, p.topics.image, p.topics.camera_pose) = ("livox/lidar".into(), "camera/image/".into(), "~/pose".into());
    p.topics.image_transport = "compressed".into();
    let t = p.input_topics();
    assert_eq!((t.lidar.as_str(), t.image.as_str(), t.camera_pose.as_str()), ("/left/livox/lidar", "/left/camera/image/compressed", "/left/ff3d/pose"));
    assert_eq!((t.camera_info.as_str(), t.tf_static.as_str()), ("/camera/color/camera_info", "/tf_static"), "absolute names stay");
}

#[test]
fn ros_domain_id_is_honoured_and_checked() {
    // One test touches the variable, so there is no race with other tests in this file.
    std::env::set_var("ROS_DOMAIN_ID", "42");
    assert_eq!(ff3d::node::ros::domain_id().unwrap(), 42);
    std::env::set_var("ROS_DOMAIN_ID", "300");
    assert!(ff3d::node::ros::domain_id().is_err());
    std::env::remove_var("ROS_DOMAIN_ID");
    assert_eq!(ff3d::node::ros::domain_id().unwrap(), 0);
}
