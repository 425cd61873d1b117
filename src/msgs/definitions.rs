//! `ros2msg` definition texts, built from the `.msg` files the way rosbag2 embeds them in
//! MCAP schemas: the top-level text, then for each dependency (recursively, once each) a line
//! of 80 `=`, `MSG: pkg/Name`, and its text.

/// (package, name, `.msg` text) of every message definition ff3d carries.
pub const MSG_FILES: &[(&str, &str, &str)] = &[
    ("builtin_interfaces", "Time", include_str!("defs/builtin_interfaces__Time.msg")),
    ("builtin_interfaces", "Duration", include_str!("defs/builtin_interfaces__Duration.msg")),
    ("std_msgs", "Header", include_str!("defs/std_msgs__Header.msg")),
    ("std_msgs", "ColorRGBA", include_str!("defs/std_msgs__ColorRGBA.msg")),
    ("sensor_msgs", "PointField", include_str!("defs/sensor_msgs__PointField.msg")),
    ("sensor_msgs", "PointCloud2", include_str!("defs/sensor_msgs__PointCloud2.msg")),
    ("sensor_msgs", "Image", include_str!("defs/sensor_msgs__Image.msg")),
    ("sensor_msgs", "CompressedImage", include_str!("defs/sensor_msgs__CompressedImage.msg")),
    ("sensor_msgs", "RegionOfInterest", include_str!("defs/sensor_msgs__RegionOfInterest.msg")),
    ("sensor_msgs", "CameraInfo", include_str!("defs/sensor_msgs__CameraInfo.msg")),
    ("geometry_msgs", "Point", include_str!("defs/geometry_msgs__Point.msg")),
    ("geometry_msgs", "Vector3", include_str!("defs/geometry_msgs__Vector3.msg")),
    ("geometry_msgs", "Quaternion", include_str!("defs/geometry_msgs__Quaternion.msg")),
    ("geometry_msgs", "Pose", include_str!("defs/geometry_msgs__Pose.msg")),
    ("geometry_msgs", "PoseStamped", include_str!("defs/geometry_msgs__PoseStamped.msg")),
    ("geometry_msgs", "Transform", include_str!("defs/geometry_msgs__Transform.msg")),
    ("geometry_msgs", "TransformStamped", include_str!("defs/geometry_msgs__TransformStamped.msg")),
    ("geometry_msgs", "PoseWithCovariance", include_str!("defs/geometry_msgs__PoseWithCovariance.msg")),
    ("tf2_msgs", "TFMessage", include_str!("defs/tf2_msgs__TFMessage.msg")),
    ("vision_msgs", "Detection3DArray", include_str!("defs/vision_msgs__Detection3DArray.msg")),
    ("vision_msgs", "Detection3D", include_str!("defs/vision_msgs__Detection3D.msg")),
    ("vision_msgs", "ObjectHypothesisWithPose", include_str!("defs/vision_msgs__ObjectHypothesisWithPose.msg")),
    ("vision_msgs", "ObjectHypothesis", include_str!("defs/vision_msgs__ObjectHypothesis.msg")),
    ("vision_msgs", "BoundingBox3D", include_str!("defs/vision_msgs__BoundingBox3D.msg")),
    ("visualization_msgs", "Marker", include_str!("defs/visualization_msgs__Marker.msg")),
    ("visualization_msgs", "MarkerArray", include_str!("defs/visualization_msgs__MarkerArray.msg")),
    ("visualization_msgs", "UVCoordinate", include_str!("defs/visualization_msgs__UVCoordinate.msg")),
    ("visualization_msgs", "MeshFile", include_str!("defs/visualization_msgs__MeshFile.msg")),
    ("diagnostic_msgs", "KeyValue", include_str!("defs/diagnostic_msgs__KeyValue.msg")),
    ("diagnostic_msgs", "DiagnosticStatus", include_str!("defs/diagnostic_msgs__DiagnosticStatus.msg")),
    ("diagnostic_msgs", "DiagnosticArray", include_str!("defs/diagnostic_msgs__DiagnosticArray.msg")),
    ("rcl_interfaces", "Log", include_str!("defs/rcl_interfaces__Log.msg")),
    ("ff3d_msgs", "Fruit", include_str!("../../msg/msg/Fruit.msg")),
    ("ff3d_msgs", "FruitArray", include_str!("../../msg/msg/FruitArray.msg")),
    ("ff3d_msgs", "NextBestView", include_str!("../../msg/msg/NextBestView.msg")),
];

const PRIMITIVES: &[&str] = &[
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring",
];

/// One field of a `.msg` file: its type (`pkg/Name` for a message, or a primitive), array
/// suffix removed, and its name. Constants are not fields.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldDef {
    pub type_name: String,
    pub array: Option<Option<usize>>, // None: scalar; Some(None): sequence; Some(Some(n)): [n]
    pub name: String,
}

/// Parses the field lines of a `.msg` text (comments, constants and blank lines skipped).
pub fn parse_fields(package: &str, text: &str) -> Vec<FieldDef> {
    let mut fields = Vec::new();
    for line in text.lines() {
        let line = line.split('#').next().unwrap_or("").trim();
        let mut parts = line.split_whitespace();
        let (Some(ty), Some(name)) = (parts.next(), parts.next()) else { continue };
        if name.contains('=') || parts.next() == Some("=") || line.contains('=') {
            continue; // a constant
        }
        let (base, array) = match ty.find('[') {
            Some(i) => {
                let inner = &ty[i + 1..ty.len() - 1];
                let len = inner.trim_start_matches("<=").parse().ok();
                // bounded sequences (`<=N`) encode like unbounded ones
                let array = if inner.is_empty() || inner.starts_with("<=") { Some(None) } else { Some(len) };
                (&ty[..i], array)
            }
            None => (ty, None),
        };
        let base = base.split("<=").next().unwrap_or(base);
        let type_name = if PRIMITIVES.contains(&base) {
            base.to_string()
        } else if base == "Header" {
            "std_msgs/Header".to_string()
        } else if base.contains('/') {
            base.replace("/msg/", "/")
        } else {
            format!("{package}/{base}")
        };
        fields.push(FieldDef { type_name, array, name: name.to_string() });
    }
    fields
}

/// The `.msg` text of `package/name`, if ff3d carries it.
pub fn msg_text(package: &str, name: &str) -> Option<&'static str> {
    MSG_FILES.iter().find(|(p, n, _)| *p == package && *n == name).map(|(_, _, t)| *t)
}

/// The full `ros2msg` definition of `package/name` with its dependencies appended.
pub fn full_definition(package: &str, name: &str) -> Option<String> {
    let mut out = msg_text(package, name)?.trim_end().to_string();
    out.push('\n');
    let mut seen = vec![format!("{package}/{name}")];
    let mut queue = dependencies(package, name)?;
    while let Some(dep) = (!queue.is_empty()).then(|| queue.remove(0)) {
        if seen.contains(&dep) {
            continue;
        }
        let (p, n) = dep.split_once('/')?;
        out.push_str(&"=".repeat(80));
        out.push_str(&format!("\nMSG: {dep}\n"));
        out.push_str(msg_text(p, n)?.trim_end());
        out.push('\n');
        queue.extend(dependencies(p, n)?);
        seen.push(dep);
    }
    Some(out)
}

fn dependencies(package: &str, name: &str) -> Option<Vec<String>> {
    let text = msg_text(package, name)?;
    Some(
        parse_fields(package, text)
            .into_iter()
            .filter(|f| f.type_name.contains('/'))
            .map(|f| f.type_name)
            .collect(),
    )
}
