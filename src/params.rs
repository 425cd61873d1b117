//! Parameters: one table below declares every parameter (name, type, default, meaning).
//! `launch_params/ff3d.yaml` holds them in ROS 2 form (`ff3d: ros__parameters: ...`, nested
//! maps giving dotted names); every subcommand but play and echo reads it, and `--param
//! key:=value` overrides. Unknown keys and wrong types are errors naming the key.

use std::path::Path;

use yaml_rust2::{Event, Yaml, YamlLoader};

/// A parameter value, as ROS 2's rcl_interfaces/ParameterValue has them.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(untagged)]
pub enum ParamValue {
    Bool(bool),
    Integer(i64),
    Double(f64),
    String(String),
    DoubleArray(Vec<f64>),
    IntegerArray(Vec<i64>),
    StringArray(Vec<String>),
    BoolArray(Vec<bool>),
}

impl ParamValue {
    /// An integer's or a double's value; None for the other types.
    pub fn as_number(&self) -> Option<f64> {
        match self {
            ParamValue::Integer(i) => Some(*i as f64),
            ParamValue::Double(d) => Some(*d),
            _ => None,
        }
    }

    pub fn type_name(&self) -> &'static str {
        match self {
            ParamValue::Bool(_) => "bool",
            ParamValue::Integer(_) => "integer",
            ParamValue::Double(_) => "double",
            ParamValue::String(_) => "string",
            ParamValue::DoubleArray(_) => "double array",
            ParamValue::IntegerArray(_) => "integer array",
            ParamValue::StringArray(_) => "string array",
            ParamValue::BoolArray(_) => "bool array",
        }
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ParamError {
    #[error("unknown parameter '{0}'")]
    Unknown(String),
    #[error("parameter '{key}' must be {expected}, got {got}")]
    WrongType { key: String, expected: &'static str, got: String },
    #[error("parameter '{key}': {reason}")]
    Invalid { key: String, reason: String },
    #[error("{path}: {reason}")]
    File { path: String, reason: String },
    #[error("override '{0}' is not of the form key:=value")]
    BadOverride(String),
}

/// A Rust type a parameter can have.
pub trait ParamType: Sized {
    const EXPECTED: &'static str;
    fn from_value(v: &ParamValue) -> Option<Self>;
    fn to_value(&self) -> ParamValue;
}

impl ParamType for bool {
    const EXPECTED: &'static str = "a bool";
    fn from_value(v: &ParamValue) -> Option<Self> {
        if let ParamValue::Bool(b) = v { Some(*b) } else { None }
    }
    fn to_value(&self) -> ParamValue {
        ParamValue::Bool(*self)
    }
}
impl ParamType for i64 {
    const EXPECTED: &'static str = "an integer";
    fn from_value(v: &ParamValue) -> Option<Self> {
        if let ParamValue::Integer(i) = v { Some(*i) } else { None }
    }
    fn to_value(&self) -> ParamValue {
        ParamValue::Integer(*self)
    }
}
impl ParamType for u32 {
    const EXPECTED: &'static str = "a non-negative integer (32-bit)";
    fn from_value(v: &ParamValue) -> Option<Self> {
        if let ParamValue::Integer(i) = v { u32::try_from(*i).ok() } else { None }
    }
    fn to_value(&self) -> ParamValue {
        ParamValue::Integer(*self as i64)
    }
}
impl ParamType for u64 {
    const EXPECTED: &'static str = "a non-negative integer";
    fn from_value(v: &ParamValue) -> Option<Self> {
        if let ParamValue::Integer(i) = v { u64::try_from(*i).ok() } else { None }
    }
    fn to_value(&self) -> ParamValue {
        ParamValue::Integer(*self as i64)
    }
}
impl ParamType for f64 {
    const EXPECTED: &'static str = "a number";
    fn from_value(v: &ParamValue) -> Option<Self> {
        match v {
            ParamValue::Double(d) => Some(*d),
            ParamValue::Integer(i) => Some(*i as f64),
            _ => None,
        }
    }
    fn to_value(&self) -> ParamValue {
        ParamValue::Double(*self)
    }
}
impl ParamType for String {
    const EXPECTED: &'static str = "a string";
    fn from_value(v: &ParamValue) -> Option<Self> {
        if let ParamValue::String(s) = v { Some(s.clone()) } else { None }
    }
    fn to_value(&self) -> ParamValue {
        ParamValue::String(self.clone())
    }
}
impl ParamType for Vec<f64> {
    const EXPECTED: &'static str = "a list of numbers";
    fn from_value(v: &ParamValue) -> Option<Self> {
        match v {
            ParamValue::DoubleArray(d) => Some(d.clone()),
            ParamValue::IntegerArray(i) => Some(i.iter().map(|x| *x as f64).collect()),
            _ => None,
        }
    }
    fn to_value(&self) -> ParamValue {
        ParamValue::DoubleArray(self.clone())
    }
}

/// One parameter as listed for `ros2 param list`, the docs and the YAML check.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamEntry {
    pub name: String,
    pub value: ParamValue,
    pub description: &'static str,
}

macro_rules! params {
    ($( $section:ident => $Section:ident { $( $field:ident : $ty:ty = $default:expr, $doc:literal; )* } )*) => {
        $(
            #[derive(Debug, Clone, PartialEq)]
            pub struct $Section { $( #[doc = $doc] pub $field: $ty, )* }
            impl Default for $Section {
                fn default() -> Self { $Section { $( $field: $default, )* } }
            }
        )*

        /// Every ff3d parameter, grouped by the first part of its dotted name, and ROS 2's
        /// own `use_sim_time`.
        #[derive(Debug, Clone, PartialEq, Default)]
        pub struct Params {
            $( pub $section: $Section, )*
            /// ROS 2's parameter (every rclcpp node has it; a launch file with `use_sim_time`
            /// passes it to every node): the node's clock follows `/clock`. Not one of ff3d's
            /// own, so not in [`Params::entries`]; ros2-client declares it.
            pub use_sim_time: bool,
        }

        impl Params {
            /// Sets one parameter by its dotted name.
            pub fn set(&mut self, key: &str, value: &ParamValue) -> Result<(), ParamError> {
                if key == USE_SIM_TIME {
                    self.use_sim_time = typed(key, value)?;
                    return Ok(());
                }
                $( $(
                    if key == concat!(stringify!($section), ".", stringify!($field)) {
                        self.$section.$field = typed(key, value)?;
                        return Ok(());
                    }
                )* )*
                Err(ParamError::Unknown(key.to_string()))
            }

            /// All parameters with their current values.
            pub fn entries(&self) -> Vec<ParamEntry> {
                vec![ $( $(
                    ParamEntry {
                        name: concat!(stringify!($section), ".", stringify!($field)).to_string(),
                        value: ParamType::to_value(&self.$section.$field),
                        description: $doc,
                    },
                )* )* ]
            }
        }
    };
}

/// The numeric parameters whose values must lie in a closed range `[low, high]`: checked by
/// [`Params::validate`] and given in the parameter descriptors (`ros2 param describe`'s min and
/// max, rqt_reconfigure's sliders). Open bounds (above 0) and bounds between parameters are
/// checked in `validate` alone, as ROS 2's ranges cannot say them.
pub const CLOSED_RANGES: &[(&str, f64, f64)] = &[
    ("detect.score_threshold", 0.0, 1.0),
    ("detect.iou_threshold", 0.0, 1.0),
    ("detect.accumulate_scans", 1.0, 100.0),
    ("markers.obstacle_period_s", 0.0, 3600.0),
    // 0 would detect nothing, or thin every cloud to a point, without a word.
    ("detect.pre_nms", 1.0, 100_000.0),
    ("detect.max_points", 1.0, 100_000_000.0),
    ("refine.min_red_ratio", 0.0, 1.0),
    ("refine.min_saturation", 0.0, 1.0),
    ("refine.uncoloured_fruit_prior", 0.0, 1.0),
    ("refine.min_visible", 0.0, 1.0),
    ("nbv.view_novelty", 0.0, 1.0),
    // Bounded so each is a valid Duration and a clock plus it cannot overflow.
    ("node.log_interval_s", 0.0, 86_400.0),
];

/// Parameter `name`'s closed range, if it has one ([`CLOSED_RANGES`]).
pub fn closed_range(name: &str) -> Option<(f64, f64)> {
    CLOSED_RANGES.iter().find(|(key, _, _)| *key == name).map(|&(_, lo, hi)| (lo, hi))
}

/// ROS 2's own parameter for simulated time, taken beside ff3d's (see [`Params::use_sim_time`]).
pub const USE_SIM_TIME: &str = "use_sim_time";

/// `value` as the type of parameter `key`, or the error naming both.
fn typed<T: ParamType>(key: &str, value: &ParamValue) -> Result<T, ParamError> {
    T::from_value(value).ok_or_else(|| ParamError::WrongType { key: key.to_string(), expected: T::EXPECTED, got: format!("{} {}", value.type_name(), describe(value)) })
}

fn describe(v: &ParamValue) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

fn s(v: &str) -> String {
    v.to_string()
}

params! {
    topics => TopicParams {
        lidar: String = s("/livox/lidar"), "Lidar point cloud (sensor_msgs/PointCloud2) in the Lidar frame.";
        image: String = s("/camera/color/image_raw"), "Camera image (sensor_msgs/Image: rgb8, bgr8, rgba8, bgra8 or mono8), the base topic of topics.image_transport.";
        image_transport: String = s("raw"), "How the camera image comes, as image_transport names it: 'raw' (sensor_msgs/Image on topics.image) or 'compressed' (sensor_msgs/CompressedImage, JPEG or PNG, on topics.image + '/compressed'; in a bag too).";
        image_rectified: bool = false, "The camera image is rectified (image_rect, image_rect_color): points are projected with CameraInfo's P and no distortion; false: raw images (image_raw), projected with K and D.";
        camera_info: String = s("/camera/color/camera_info"), "Camera intrinsics (sensor_msgs/CameraInfo) of the image topic.";
        camera_pose: String = s("/camera_pose"), "Camera optical frame pose in the base frame (geometry_msgs/PoseStamped).";
        tf_static: String = s("/tf_static"), "Static transforms (tf2_msgs/TFMessage), source of the Lidar-camera extrinsic.";
        colored_points: String = s("~/colored_points"), "Output: coloured cloud (sensor_msgs/PointCloud2 with packed rgb); '~/' is the node's name.";
        detections: String = s("~/detections"), "Output: this scan's detections (vision_msgs/Detection3DArray, camera optical frame).";
        fruits: String = s("~/fruits"), "Output: the global fruit map (ff3d_msgs/FruitArray, base frame).";
        markers: String = s("~/markers"), "Output: RViz markers (visualization_msgs/MarkerArray): the fruits and the NBV arrow, with every map update.";
        obstacle_markers: String = s("~/obstacle_markers"), "Output: the obstacle Gaussians as RViz markers (visualization_msgs/MarkerArray, one 2-sigma ellipsoid each), at most once per markers.obstacle_period_s.";
        nbv_goal: String = s("~/nbv_goal"), "Output: next camera pose for the arm (geometry_msgs/PoseStamped, base frame).";
        nbv: String = s("~/nbv"), "Output: the plan behind the goal (ff3d_msgs/NextBestView, with the UR5 joint solution).";
        diagnostics: String = s("/diagnostics"), "Output: per-stage latency, queue depth and drop counters (diagnostic_msgs/DiagnosticArray).";
        ground_truth: String = s("/ff3d/ground_truth"), "Simulator ground truth per scan (ff3d_msgs/FruitArray, base frame).";
    }
    node => NodeParams {
        name: String = s("ff3d"), "Node name (also the '~/' of output topics); a launch file's -r __node:= overrides it.";
        namespace: String = s("/"), "Node namespace; -r __ns:= overrides it.";
        sensor_qos_reliable: bool = false, "Subscribe to the sensor topics reliably (true) or best effort, as ROS sensor-data QoS (false).";
        sensor_qos_depth: u32 = 5, "History depth (keep last) of the sensor subscriptions.";
        queue_depth: u32 = 2, "Synchronized scans waiting for the worker at most; a newer scan replaces the oldest (latest wins), counted as dropped.";
        log_interval_s: f64 = 5.0, "The same warning (a malformed message, a drop) is logged at most once per this interval.";
        diagnostics_period_s: f64 = 1.0, "How often diagnostics are published (s).";
    }
    frames => FrameParams {
        base: String = s("base_link"), "Robot base frame (UR5 base); the fruit map lives here; a camera pose in another frame is refused and counted.";
        camera: String = s("camera_color_optical_frame"), "Camera optical frame (z forward, x right, y down) when neither the image's nor CameraInfo's header.frame_id names one.";
        lidar: String = s("lidar_link"), "Lidar frame, used to look the extrinsic up on /tf_static.";
    }
    extrinsic => ExtrinsicParams {
        source: String = s("tf_static"), "Where T_camera_lidar comes from: 'tf_static' (the topic, falling back to the values below until it arrives) or 'param' (the values below only).";
        translation: Vec<f64> = vec![0.0, 0.0, 0.0], "T_camera_lidar translation [x, y, z] in m: the Lidar origin in the camera optical frame.";
        rotation: Vec<f64> = vec![0.0, 0.0, 0.0, 1.0], "T_camera_lidar rotation as a unit quaternion [x, y, z, w].";
    }
    sync => SyncParams {
        slop_s: f64 = 0.05, "Approximate-time sync: largest stamp difference between a cloud and its image or pose (s).";
        max_pending: u32 = 8, "Clouds waiting for their image or pose at most; older ones are dropped and counted.";
        require_pose: bool = false, "Drop clouds with no camera pose within the slop (true), or colour them in the camera frame only, without a map update (false: a cloud waits for its pose until the next cloud arrives, and no longer once three clouds went without any pose ever arriving).";
    }
    detect => DetectParamsYaml {
        weights: String = s("models/ff3d_compact.safetensors"), "Detector weight file (safetensors with the model config in its metadata).";
        executor: String = s("auto"), "Detector executor: 'auto' (a hardware GPU through wgpu when there is one, else the CPU), 'gpu' (any wgpu adapter, software ones included) or 'cpu'.";
        score_threshold: f64 = 0.2, "Detections scoring below this (sigmoid(cls) x sigmoid(centerness)) in a grid-shift pass are not kept; the passes' boxes are fused with the mean of their scores, a pass that missed the fruit counting 0, so with detect.grid_shifts 2 a fruit one pass found is reported at half its score (it may be below this); 0.2 was the best-F1 threshold (IoU 0.25, two passes) of the earlier models on the validation set; the shipped model's is 0.18 there (F1 0.896, ff3d eval).";
        iou_threshold: f64 = 0.25, "Axis-aligned 3D NMS: a detection overlapping a better one by more than this IoU is dropped.";
        pre_nms: u32 = 1000, "Candidates kept per head level before NMS.";
        accumulate_scans: u32 = 1, "Scans from one camera pose merged for each detection: the detector runs once per this many consecutive scans (or fewer, when the camera moves) on their merged coloured cloud; 1 detects every scan alone.";
        window_timeout_s: f64 = 1.0, "An open window of detect.accumulate_scans scans is detected once no scan has joined it for this long (s), so the last view's scans are not held back: the node detects it after this much time without a scan, and a scan stamped more than this after the window's last (or before it) starts a new one, in the node and in replay alike.";
        grid_shifts: u32 = 2, "Test-time grid shifts: detect each scan this many times (1, 2, 4 or 8), the points shifted by corners of a cube of half the finest head spacing, and fuse the boxes; more accurate boxes at that many times the latency (2: held-out AP@0.5 +0.07 at 2x).";
        max_points: u32 = 1_000_000, "Clouds with more coloured points are thinned evenly to this many before detection (bounds latency and memory).";
        max_range_m: f64 = 10.0, "Points farther than this from the camera are not given to the detector (m; counted): the detector's cost grows with the space its points span, not their number (a Lidar looking along a row sees tens of metres of ground); 0 gives it every point.";
    }
    refine => RefineParamsYaml {
        enabled: bool = true, "Refine each detection's centre and diameter by fitting a sphere to the Lidar returns through and around it (range-noise likelihood, the detection as prior); needs the Lidar origin from the extrinsic.";
        range_noise_m: f64 = 0.02, "Lidar range noise, standard deviation (m); 0.02 is the Livox Mid-70's specification and the simulator's. Set while running, it applies from the next scan; the returns the map already keeps for each fruit's fit keep the margin (4 x this) they were selected with.";
        centre_prior_m: f64 = 0.01, "The detector's centre scatter per axis, the fit's prior (m).";
        diameter_prior_m: f64 = 0.01, "The detector's diameter scatter, the fit's prior (m).";
        min_red_ratio: f64 = 0.45, "Returns whose colour has R / (R + G) at least this may be the fruit's (red and yellow apples; green leaves are below 0.4); 0 treats every colour alike (green varieties).";
        min_saturation: f64 = 0.42, "Returns whose colour has HSV saturation (max - min) / max below this are not the fruit's: bark, stems and soil are brown (R / (R + G) about 0.55, so they pass min_red_ratio) but dull (about 0.37); apples are vivid (yellow-green 0.46 and more, red 0.7); 0 turns the test off.";
        uncoloured_fruit_prior: f64 = 0.25, "The chance that a return the camera did not see (no colour: outside the image or hidden by parallax) on a ray the fitted sphere covers is the fruit's rather than something in front of it. Many are leaves beside the fruit that the fruit hides from the camera, at its depth within the range noise: at 0.5 fits grew onto them (trials: 0.25 gave 0.9 mm lower centre and 0.5 mm lower diameter error than 0.5; 0 is worse than both).";
        leaf_gap_sigmas: f64 = 2.0, "How far behind the fitted sphere's surface, in range-noise standard deviations, a return of another colour on a ray the sphere covers may lie and still count as something in front of it: leaves pressed against a fruit lie within the range noise of its surface, and with 0 each one the sphere covers costs up to ln 2, so fits shrink off them. The gap shrinks towards the rim with the cosine of the incidence: there a return a little behind the surface is as likely from a leaf beside or behind the fruit, and a sphere with the whole gap grew onto those.";
        fill_radius_mrad: f64 = 4.0, "An uncoloured return (the colouriser's occlusion test hid it; most are the surface's own returns that range noise pushed back) takes the colour that at least 80 % of the coloured returns within this angle of its ray (mrad; ranges within 5 x range_noise_m) agree on; 0: uncoloured returns stay so.";
        min_visible: f64 = 0.15, "Fits where in every view fewer than this share of the rays the sphere covers see fruit-coloured returns on its surface are not trusted (the sphere may have slid under a leaf); the detection stays. With the leaf gap and the colour fill, fits of apples seen 30-50 % whole beat the boxes (trials, session 27, 0.3); with the Lidar's scan pattern since session 53 (denser on each apple) so do fits of apples seen 15-30 % whole (trials, session 55: the random view's scenes, the same views either way, each newly trusted fit against its box).";
        max_diameter_change_m: f64 = 0.025, "Fits whose diameter differs from the detections' by more than this are not trusted (m): a sphere that shrank onto a patch of a fruit's surface sees fruit in every ray it covers, so it passes min_visible (trials: a 32 mm fit on an 86 mm apple the detector had placed within 3 mm). Fits within 3 mm of the true diameter moved the detections' by at most 19 mm in 60 trial scenes.";
        min_points: u32 = 15, "Returns the fitted sphere must explain (within 2 sigma of its surface); with fewer the detection stays as the network gave it.";
    }
    map => MapParamsYaml {
        merge: String = s("fusion"), "How a detection joins the fruit it matches: 'fusion' averages weighted by score x visibility (0.8-1.4 mm lower centre error after 3 views in 30 trials), 'nms' keeps the more confident (the paper).";
        refined_weight: f64 = 10.0, "Fusion weight of a sphere-fitted detection (refine.enabled) relative to a network box of the same score and visibility: about the ratio of their precisions (single-view centre scatter about 3 mm against 10 mm).";
        merge_iou: f64 = 0.2, "A detection matches a map fruit when their boxes (cubes of the diameters, base_link) overlap by more than this IoU.";
        min_observations: u32 = 1, "A map fruit is reported (fruit map, markers, the replay's and trials' scores) once this many scans detected it; until then it is a candidate the planner still looks at, and no fit's neighbour in the sphere fits. 2 suits an arm that holds each pose for several scans (fewer false positives).";
        crop_box_m: Vec<f64> = vec![], "Region of interest in the base frame, [x_min, y_min, z_min, x_max, y_max, z_max] (m): detections whose centre lies outside it are not mapped (the soil, fallen fruit, the next row), and counted; [] (the default) maps every detection.";
    }
    obstacles => ObstacleParamsYaml {
        voxel_size_m: f64 = 0.04, "Obstacle voxel edge: one Gaussian per voxel of non-fruit points (m).";
        min_points: u32 = 6, "Voxels with fewer points give no Gaussian.";
        min_scale_m: f64 = 0.004, "Gaussian standard deviations are floored at this, so flat leaf patches stay non-degenerate (m).";
        fruit_margin_m: f64 = 0.01, "Points within a detected fruit's radius plus this belong to the fruit, not the obstacles (m).";
        max_range_m: f64 = 0.0, "Returns farther than this from the Lidar give no obstacle Gaussian (m; counted): bounds the obstacle map, and its cost, to what can stand between the camera and a fruit (the far ground, the next row); 0 takes every return.";
    }
    markers => MarkerParams {
        publish_obstacles: bool = true, "Publish the obstacle Gaussians on topics.obstacle_markers (false: one array that deletes them, then none).";
        obstacle_period_s: f64 = 1.0, "The obstacle markers go out at most once per this much scan time (s, by the scans' stamps, so a replay publishes as the robot did; thousands of ellipsoids are the node's largest message), and at once after a map reset or a jump back in the stamps; 0: with every map update.";
    }
    nbv => NbvParamsYaml {
        model: String = s("paper"), "Information gain: 'paper' (IG = sum of 1 - I, I normalised by the Gaussian count) or 'beer_lambert' (IG = sum of exp(-k * un-normalised I)).";
        extinction_per_m: f64 = 100.0, "Beer-Lambert k: extinction per metre at a Gaussian's centre (1/m).";
        occlusion_threshold_m: f64 = 0.01, "A fruit stays under-observed until a view saw it with an un-normalised occlusion (sum of integrals, m) below this.";
        current_view_in_frame: bool = false, "true: the current camera's clear line of sight takes a fruit out of the under-observed set only when the fruit lies inside its image (the field of view from CameraInfo); false (the trials' setting through session 51): any fruit the line from the camera reaches clearly, behind the camera or outside the frame too.";
        skip_fitted: bool = false, "true: a fruit whose sphere fit is trusted (refine.*) leaves the under-observed set too, its returns having fixed its centre and size; false: the occlusion test alone (the paper; in the trials the two are level).";
        iterations: u32 = 12, "Gradient-ascent iterations per start (Algorithm 1's iteration threshold).";
        starts: u32 = 5, "Starts sampled on the view sphere, besides the current camera position.";
        view_distance_m: f64 = 1.1, "Radius of the start sphere around the under-observed fruits (m); at least min_target_distance_m, so the starts on it are feasible.";
        trust_region_m: f64 = 0.05, "Initial trust-region radius of a step (m).";
        min_step_m: f64 = 0.002, "A start stops when its trust region shrinks below this (m).";
        reach_min_m: f64 = 0.3, "Camera at least this far from the UR5 shoulder joint (m).";
        reach_max_m: f64 = 0.8, "Camera at most this far from the UR5 shoulder joint (m).";
        standoff_m: f64 = 0.12, "Camera at least this far from every obstacle Gaussian and fruit (m).";
        min_target_distance_m: f64 = 1.0, "Camera at least this far from the under-observed fruits' centroid, so the view still covers the canopy (m; 1.0 measured better than 0.55 in the trials, session 18).";
        height_min_m: f64 = 0.0, "Lowest camera height in base_link (m).";
        height_max_m: f64 = 0.9, "Highest camera height in base_link (m).";
        cull_sigma: f64 = 5.0, "Gaussians farther than this many standard deviations from a ray are skipped (error below exp(-k^2/2) each).";
        frame_term: bool = false, "true: each target's gain counts only as far as the target lies inside the camera's frame at the candidate pose (needs the camera's intrinsics); false: the paper's gain, blind to the frame.";
        frame_edge: f64 = 0.9, "With frame_term: a target's gain is halved at this fraction of the way from the image centre to its edge (1 = on the edge); it counts fully up to 0.1 less and not at all from 0.1 more.";
        view_novelty: f64 = 0.0, "How much a target's gain depends on a new viewing direction (0..1; not in the paper): the gain is weighted by 1 - w + w x the product over the earlier views that detected the fruit of (1 - cos angle)/2, the angle at the fruit between the candidate camera and that view; 0: the paper's gain.";
        camera_in_tool0_translation: Vec<f64> = vec![0.0, -0.06, 0.03], "T_tool0_camera translation (m): where the camera optical frame sits on the UR5 flange.";
        camera_in_tool0_rotation: Vec<f64> = vec![0.0, 0.0, 0.0, 1.0], "T_tool0_camera rotation as a unit quaternion [x, y, z, w].";
    }
    colorize => ColorizeParamsYaml {
        min_depth_m: f64 = 0.05, "Points nearer than this along the optical axis count as behind the camera (m).";
        depth_tolerance_m: f64 = 0.08, "Occlusion test: a point deeper than the nearest surface around its pixel by more than this is hidden (m); about 4 x the Lidar range noise: the nearest of a pixel neighbourhood's noisy depths lies about 2 sigma in front of the surface, so at 0.05 a quarter of an apple's own returns were hidden.";
        depth_tolerance_ratio: f64 = 0.02, "Occlusion test: extra tolerance per metre of depth (fraction of the nearer depth).";
        zbuffer_cell_px: u32 = 3, "Occlusion test z-buffer cell (pixels); about the spacing of projected Lidar points.";
        occlusion_test: bool = true, "Run the Lidar-camera parallax occlusion test (disable only to measure its effect).";
        output_frame: String = s("base"), "Frame of the coloured cloud: 'base' (when a camera pose is matched; else camera) or 'camera'.";
    }
}

impl DetectParamsYaml {
    pub fn to_detect(&self) -> crate::infer::DetectParams {
        crate::infer::DetectParams { score_threshold: self.score_threshold, iou_threshold: self.iou_threshold, pre_nms: self.pre_nms as usize, grid_shifts: self.grid_shifts as usize }
    }
}

impl RefineParamsYaml {
    pub fn to_refine(&self) -> crate::infer::refine::RefineParams {
        crate::infer::refine::RefineParams { range_noise_m: self.range_noise_m, centre_prior_m: self.centre_prior_m, diameter_prior_m: self.diameter_prior_m, min_red_ratio: self.min_red_ratio, min_saturation: self.min_saturation, uncoloured_fruit_prior: self.uncoloured_fruit_prior, leaf_gap_sigmas: self.leaf_gap_sigmas, fill_radius_rad: self.fill_radius_mrad * 1e-3, min_visible: self.min_visible, max_diameter_change_m: self.max_diameter_change_m, min_points: self.min_points as usize }
    }
}

impl Params {
    /// A topic name with `~/` resolved against the node's namespace and name (`/ff3d/x` by
    /// default) and relative names against the namespace, as rcl does.
    pub fn resolve_topic(&self, topic: &str) -> String {
        let ns = self.node.namespace.trim_end_matches('/');
        if let Some(rest) = topic.strip_prefix("~/") {
            format!("{ns}/{}/{rest}", self.node.name)
        } else if topic.starts_with('/') {
            topic.to_string()
        } else {
            format!("{ns}/{topic}")
        }
    }
}

/// The full names of the topics ff3d reads ([`Params::input_topics`]); the node's are after
/// its `-r` remaps.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InputTopics {
    pub lidar: String,
    /// With the image transport's suffix (`topics.image_transport`).
    pub image: String,
    pub camera_info: String,
    pub camera_pose: String,
    pub tf_static: String,
}

impl ObstacleParamsYaml {
    /// `max_range_m` as the world takes it: None for 0 (every return).
    pub fn obstacle_range(&self) -> Option<f64> {
        (self.max_range_m > 0.0).then_some(self.max_range_m)
    }

    pub fn to_obstacles(&self) -> crate::nbv::gaussian::ObstacleParams {
        crate::nbv::gaussian::ObstacleParams { voxel_size: self.voxel_size_m, min_points: self.min_points, min_scale: self.min_scale_m }
    }
}

impl MapParamsYaml {
    pub fn to_map(&self) -> Result<crate::mapping::MapParams, ParamError> {
        let merge = match self.merge.as_str() {
            "nms" => crate::mapping::MergeMode::Nms,
            "fusion" => crate::mapping::MergeMode::Fusion,
            other => return Err(ParamError::Invalid { key: "map.merge".into(), reason: format!("must be 'nms' or 'fusion', got '{other}'") }),
        };
        if !(self.refined_weight > 0.0 && self.refined_weight.is_finite()) {
            return Err(ParamError::Invalid { key: "map.refined_weight".into(), reason: format!("must be a finite number > 0, got {}", self.refined_weight) });
        }
        if self.min_observations == 0 {
            return Err(ParamError::Invalid { key: "map.min_observations".into(), reason: "must be at least 1, got 0".into() });
        }
        let crop_box = match self.crop_box_m.as_slice() {
            [] => None,
            [x0, y0, z0, x1, y1, z1] if [x0, y0, z0, x1, y1, z1].iter().all(|v| v.is_finite()) && x0 < x1 && y0 < y1 && z0 < z1 => Some(([*x0, *y0, *z0], [*x1, *y1, *z1])),
            other => {
                return Err(ParamError::Invalid { key: "map.crop_box_m".into(), reason: format!("must be [] or six finite numbers [x_min, y_min, z_min, x_max, y_max, z_max] with each minimum below its maximum, got {other:?}") })
            }
        };
        Ok(crate::mapping::MapParams { merge, merge_iou: self.merge_iou, refined_weight: self.refined_weight, min_observations: self.min_observations, crop_box })
    }
}

impl NbvParamsYaml {
    /// `T_tool0_camera` from the two parameters.
    pub fn t_tool0_camera(&self) -> Result<crate::geometry::Iso, ParamError> {
        let (t, q) = (&self.camera_in_tool0_translation, &self.camera_in_tool0_rotation);
        if t.len() != 3 || q.len() != 4 {
            return Err(ParamError::Invalid { key: "nbv.camera_in_tool0_translation".into(), reason: format!("needs 3 translation and 4 rotation values, got {} and {}", t.len(), q.len()) });
        }
        crate::geometry::iso_from_parts([t[0], t[1], t[2]], [q[0], q[1], q[2], q[3]]).map_err(|e| ParamError::Invalid { key: "nbv.camera_in_tool0_rotation".into(), reason: e.to_string() })
    }

    pub fn to_nbv(&self) -> Result<crate::nbv::planner::NbvParams, ParamError> {
        use crate::nbv::occlusion::VisibilityModel;
        let model = match self.model.as_str() {
            "paper" => VisibilityModel::Paper,
            "beer_lambert" => VisibilityModel::BeerLambert { extinction_per_m: self.extinction_per_m },
            other => return Err(ParamError::Invalid { key: "nbv.model".into(), reason: format!("must be 'paper' or 'beer_lambert', got '{other}'") }),
        };
        // The planner samples 64 sphere points per start; these keep a plan within memory and
        // seconds (the defaults are 5 and 12).
        for (key, v, max) in [("nbv.starts", self.starts, 1000), ("nbv.iterations", self.iterations, 10_000)] {
            if v > max {
                return Err(ParamError::Invalid { key: key.into(), reason: format!("must be at most {max}, got {v}") });
            }
        }
        Ok(crate::nbv::planner::NbvParams {
            model,
            occlusion_threshold_m: self.occlusion_threshold_m,
            skip_fitted: self.skip_fitted,
            current_view_in_frame: self.current_view_in_frame,
            iterations: self.iterations,
            starts: self.starts,
            view_distance_m: self.view_distance_m,
            trust_region_m: self.trust_region_m,
            min_step_m: self.min_step_m,
            reach_min_m: self.reach_min_m,
            reach_max_m: self.reach_max_m,
            standoff_m: self.standoff_m,
            min_target_distance_m: self.min_target_distance_m,
            height_min_m: self.height_min_m,
            height_max_m: self.height_max_m,
            cull_sigma: self.cull_sigma,
            frame_edge: self.frame_term.then_some(self.frame_edge),
            view_novelty: self.view_novelty,
        })
    }
}

impl ColorizeParamsYaml {
    pub fn to_colorize(&self) -> crate::sensor::colorize::ColorizeParams {
        crate::sensor::colorize::ColorizeParams {
            min_depth_m: self.min_depth_m,
            depth_tolerance_m: self.depth_tolerance_m,
            depth_tolerance_ratio: self.depth_tolerance_ratio,
            zbuffer_cell_px: self.zbuffer_cell_px,
            occlusion_test: self.occlusion_test,
        }
    }
}

/// Provenance key of a weight file (and field of a dataset's `index.json`) holding the
/// colouriser settings its training clouds were coloured with.
pub const TRAINING_COLORIZE_KEY: &str = "colorize";

/// Where two colouring records ([`ColorizeParamsYaml::record`]) differ, one
/// "colorize.KEY RECORDED (OTHER_NAME: OTHER)" per setting both hold; None when they agree.
pub fn colouring_differences(recorded: &serde_json::Value, other: &serde_json::Value, other_name: &str) -> Option<String> {
    let diffs: Vec<String> = other
        .as_object()
        .into_iter()
        .flatten()
        .filter_map(|(k, v)| recorded.get(k).filter(|r| *r != v).map(|r| format!("colorize.{k} {r} ({other_name}: {v})")))
        .collect();
    (!diffs.is_empty()).then(|| diffs.join(", "))
}

/// The colouring a weight file's training clouds had (its `colorize` provenance); None for
/// files that do not record it.
pub fn training_colouring(provenance: &std::collections::BTreeMap<String, String>) -> Option<serde_json::Value> {
    serde_json::from_str(provenance.get(TRAINING_COLORIZE_KEY)?).ok()
}

impl ColorizeParamsYaml {
    /// The settings that decide which returns get a colour: what a detector learns from.
    pub fn record(&self) -> serde_json::Value {
        serde_json::json!({
            "min_depth_m": self.min_depth_m,
            "depth_tolerance_m": self.depth_tolerance_m,
            "depth_tolerance_ratio": self.depth_tolerance_ratio,
            "zbuffer_cell_px": self.zbuffer_cell_px,
            "occlusion_test": self.occlusion_test,
        })
    }

    /// Where these settings differ from a recorded colouring (`record`), one
    /// "colorize.KEY RECORDED (this run: VALUE)" per setting; None when they agree. A detector
    /// fed clouds coloured otherwise than its training set is measured on neither (the shipped
    /// model: held-out AP@0.5 0.665 at depth_tolerance_m 0.05, 0.545 at 0.08).
    pub fn differs_from(&self, recorded: &serde_json::Value) -> Option<String> {
        colouring_differences(recorded, &self.record(), "this run")
    }

    /// A warning when a weight file records that its training clouds were coloured otherwise
    /// than these settings colour (its `colorize` provenance); None when it agrees or does not
    /// say (files trained before the record, converted datasets).
    pub fn check_weights(&self, provenance: &std::collections::BTreeMap<String, String>) -> Option<String> {
        self.differs_from(&training_colouring(provenance)?).map(|d| format!("the detector was trained on clouds coloured with {d}; its accuracy was measured on its own colouring"))
    }
}

/// Whether a running node applies a change of this parameter (`ros2 param set`) from its next
/// scan. The others are read at start: topics, QoS and names shape the subscriptions, frames
/// and the extrinsic's source the synchroniser's lookups, `detect.weights` and
/// `detect.executor` the loaded model, and `obstacles.*` the voxel grid the obstacle Gaussians
/// have grown on scan by scan.
pub fn applies_while_running(name: &str) -> bool {
    match name.split('.').next() {
        Some("detect") => !matches!(name, "detect.weights" | "detect.executor"),
        Some("refine" | "map" | "nbv" | "colorize" | "markers") => true,
        _ => false,
    }
}

impl Params {
    /// Checks values that a type alone does not pin down.
    pub fn validate(&self) -> Result<(), ParamError> {
        let invalid = |key: &str, reason: String| Err(ParamError::Invalid { key: key.into(), reason });
        // ROS 2 namespaces are absolute; a relative one would make relative topic names
        // relative (`left/ff3d/...`) where replay and the node resolve them.
        if !self.node.namespace.starts_with('/') {
            return invalid("node.namespace", format!("must start with '/' (ROS 2 namespaces are absolute), got '{}'", self.node.namespace));
        }
        if !["tf_static", "param"].contains(&self.extrinsic.source.as_str()) {
            return invalid("extrinsic.source", format!("must be 'tf_static' or 'param', got '{}'", self.extrinsic.source));
        }
        if self.extrinsic.translation.len() != 3 {
            return invalid("extrinsic.translation", format!("needs 3 values, got {}", self.extrinsic.translation.len()));
        }
        if self.extrinsic.rotation.len() != 4 {
            return invalid("extrinsic.rotation", format!("needs 4 values [x, y, z, w], got {}", self.extrinsic.rotation.len()));
        }
        if let Err(e) = self.extrinsic_iso() {
            return invalid("extrinsic.rotation", e.to_string());
        }
        if !(self.sync.slop_s >= 0.0) {
            return invalid("sync.slop_s", format!("must be >= 0, got {}", self.sync.slop_s));
        }
        if self.sync.max_pending == 0 {
            return invalid("sync.max_pending", "must be at least 1".into());
        }
        if self.colorize.zbuffer_cell_px == 0 {
            return invalid("colorize.zbuffer_cell_px", "must be at least 1".into());
        }
        for (key, v) in [
            ("colorize.min_depth_m", self.colorize.min_depth_m),
            ("colorize.depth_tolerance_m", self.colorize.depth_tolerance_m),
            ("colorize.depth_tolerance_ratio", self.colorize.depth_tolerance_ratio),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return invalid(key, format!("must be a finite number >= 0, got {v}"));
            }
        }
        for entry in self.entries() {
            let (Some((lo, hi)), Some(v)) = (closed_range(&entry.name), entry.value.as_number()) else { continue };
            if !(lo..=hi).contains(&v) {
                return invalid(&entry.name, format!("must be {lo} to {hi}, got {v}"));
            }
        }
        self.map.to_map()?;
        self.nbv.to_nbv()?;
        self.nbv.t_tool0_camera()?;
        if !(self.map.merge_iou > 0.0 && self.map.merge_iou < 1.0) {
            return invalid("map.merge_iou", format!("must be within (0, 1), got {}", self.map.merge_iou));
        }
        for (key, v) in [
            ("obstacles.voxel_size_m", self.obstacles.voxel_size_m),
            ("obstacles.min_scale_m", self.obstacles.min_scale_m),
            ("nbv.extinction_per_m", self.nbv.extinction_per_m),
            ("nbv.view_distance_m", self.nbv.view_distance_m),
            ("nbv.trust_region_m", self.nbv.trust_region_m),
            ("nbv.min_step_m", self.nbv.min_step_m),
            ("nbv.reach_max_m", self.nbv.reach_max_m),
            ("nbv.cull_sigma", self.nbv.cull_sigma),
            ("nbv.frame_edge", self.nbv.frame_edge),
            ("refine.range_noise_m", self.refine.range_noise_m),
            ("refine.centre_prior_m", self.refine.centre_prior_m),
            ("refine.diameter_prior_m", self.refine.diameter_prior_m),
            ("refine.max_diameter_change_m", self.refine.max_diameter_change_m),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return invalid(key, format!("must be a finite number > 0, got {v}"));
            }
        }
        for (key, v) in [("obstacles.fruit_margin_m", self.obstacles.fruit_margin_m), ("obstacles.max_range_m", self.obstacles.max_range_m), ("detect.max_range_m", self.detect.max_range_m), ("nbv.occlusion_threshold_m", self.nbv.occlusion_threshold_m), ("nbv.reach_min_m", self.nbv.reach_min_m), ("nbv.standoff_m", self.nbv.standoff_m), ("nbv.min_target_distance_m", self.nbv.min_target_distance_m), ("refine.leaf_gap_sigmas", self.refine.leaf_gap_sigmas), ("refine.fill_radius_mrad", self.refine.fill_radius_mrad)] {
            if !(v >= 0.0 && v.is_finite()) {
                return invalid(key, format!("must be a finite number >= 0, got {v}"));
            }
        }
        if self.nbv.reach_min_m >= self.nbv.reach_max_m {
            return invalid("nbv.reach_min_m", format!("must be below nbv.reach_max_m ({}), got {}", self.nbv.reach_max_m, self.nbv.reach_min_m));
        }
        if self.nbv.view_distance_m < self.nbv.min_target_distance_m {
            // Every start on the view sphere would be nearer the targets than the camera may be.
            return invalid("nbv.view_distance_m", format!("must be at least nbv.min_target_distance_m ({}), got {}", self.nbv.min_target_distance_m, self.nbv.view_distance_m));
        }
        if !(self.nbv.height_min_m < self.nbv.height_max_m) {
            return invalid("nbv.height_min_m", format!("must be below nbv.height_max_m ({}), got {}", self.nbv.height_max_m, self.nbv.height_min_m));
        }
        if self.node.queue_depth == 0 || self.node.sensor_qos_depth == 0 {
            return invalid("node.queue_depth", "node.queue_depth and node.sensor_qos_depth must be at least 1".into());
        }
        if !(self.node.diagnostics_period_s > 0.0 && self.node.diagnostics_period_s <= 3600.0) {
            return invalid("node.diagnostics_period_s", format!("must be above 0 and at most 3600 s, got {:?}", self.node.diagnostics_period_s));
        }
        if !(self.detect.window_timeout_s > 0.0 && self.detect.window_timeout_s <= 3600.0) {
            return invalid("detect.window_timeout_s", format!("must be above 0 and at most 3600 s, got {}", self.detect.window_timeout_s));
        }
        if ![1, 2, 4, 8].contains(&self.detect.grid_shifts) {
            return invalid("detect.grid_shifts", format!("must be 1, 2, 4 or 8, got {}", self.detect.grid_shifts));
        }
        if !["auto", "gpu", "cpu"].contains(&self.detect.executor.as_str()) {
            return invalid("detect.executor", format!("must be 'auto', 'gpu' or 'cpu', got '{}'", self.detect.executor));
        }
        if !["raw", "compressed"].contains(&self.topics.image_transport.as_str()) {
            return invalid("topics.image_transport", format!("must be 'raw' or 'compressed', got '{}'", self.topics.image_transport));
        }
        if !["base", "camera"].contains(&self.colorize.output_frame.as_str()) {
            return invalid("colorize.output_frame", format!("must be 'base' or 'camera', got '{}'", self.colorize.output_frame));
        }
        Ok(())
    }

    /// The topic the camera image comes on, resolved ([`Params::resolve_topic`]):
    /// `topics.image`, or image_transport's `topics.image/compressed` for the compressed
    /// transport.
    pub fn image_topic(&self) -> String {
        let base = self.resolve_topic(&self.topics.image);
        match self.topics.image_transport.as_str() {
            "compressed" => format!("{}/compressed", base.trim_end_matches('/')),
            _ => base,
        }
    }

    /// The input topics resolved as the node subscribes them before any `-r` remap. Bags are
    /// read and written with these, so a params file with relative names (`livox/lidar` under
    /// `node.namespace` `/left`) replays as the node runs.
    pub fn input_topics(&self) -> InputTopics {
        let t = &self.topics;
        InputTopics {
            lidar: self.resolve_topic(&t.lidar),
            image: self.image_topic(),
            camera_info: self.resolve_topic(&t.camera_info),
            camera_pose: self.resolve_topic(&t.camera_pose),
            tf_static: self.resolve_topic(&t.tf_static),
        }
    }

    /// The extrinsic given as parameters, `T_camera_lidar`.
    pub fn extrinsic_iso(&self) -> Result<crate::geometry::Iso, crate::geometry::PoseError> {
        let t = &self.extrinsic.translation;
        let q = &self.extrinsic.rotation;
        let get = |v: &Vec<f64>, i: usize| v.get(i).copied().unwrap_or(f64::NAN);
        crate::geometry::iso_from_parts([get(t, 0), get(t, 1), get(t, 2)], [get(q, 0), get(q, 1), get(q, 2), get(q, 3)])
    }

    /// Applies the parameters of a ROS 2 params file for node `node_name`: entries under the
    /// node's name (optionally namespaced, `/ns/name` or nested `/ns: name:`) and `/**`. A
    /// fully qualified `node_name` (`/left/ff3d`) takes only the keys of its namespace (see
    /// [`node_key_matches`]); a bare one any namespace's.
    pub fn apply_file(&mut self, path: &Path, node_name: &str) -> Result<(), ParamError> {
        let file_err = |reason: String| ParamError::File { path: path.display().to_string(), reason };
        let text = std::fs::read_to_string(path).map_err(|e| file_err(e.to_string()))?;
        let docs = load_yaml(&text).map_err(file_err)?;
        let Some(root) = docs.first() else { return Ok(()) };
        let mut blocks = Vec::new();
        collect_parameter_blocks(root, node_name, &mut Vec::new(), &mut blocks).map_err(file_err)?;
        if blocks.is_empty() {
            return Err(file_err(format!("no 'ros__parameters' block for node '{node_name}' or '/**'")));
        }
        for block in blocks {
            let mut flat = Vec::new();
            flatten(block, "", &mut flat).map_err(file_err)?;
            for (key, value) in flat {
                self.set(&key, &value)?;
            }
        }
        Ok(())
    }

    /// Applies `key:=value` overrides (values are YAML scalars or lists).
    pub fn apply_overrides<S: AsRef<str>>(&mut self, overrides: &[S]) -> Result<(), ParamError> {
        for o in overrides {
            let o = o.as_ref();
            let (key, value) = o.split_once(":=").ok_or_else(|| ParamError::BadOverride(o.to_string()))?;
            let yaml = load_yaml(value)
                .ok()
                .and_then(|d| d.into_iter().next())
                .unwrap_or(Yaml::String(value.to_string()));
            let value = yaml_to_value(&yaml).map_err(|reason| ParamError::Invalid { key: key.to_string(), reason })?;
            self.set(key.trim(), &value)?;
        }
        Ok(())
    }

    /// Defaults, then the file (when given or when the default file exists), then overrides,
    /// then validation.
    pub fn load(file: Option<&Path>, overrides: &[String]) -> Result<Self, ParamError> {
        let mut params = Params::default();
        if let Some(path) = file {
            params.apply_file(path, "ff3d")?;
        }
        params.apply_overrides(overrides)?;
        params.validate()?;
        Ok(params)
    }
}

/// Whether a params file's node key (`ff3d`, `/left/ff3d`, `/**`, `/*/ff3d`, `/left/**`)
/// names node `node`: a bare name (`ff3d`) matches a key of that name in any namespace; a
/// fully qualified one (`/left/ff3d`, when the node is given a namespace) matches keys from
/// the root as rcl matches them, `*` standing for one name and `**` for any number (`/ff3d` is
/// the root namespace's only), and a key without a leading '/' (`ff3d:`) in any namespace.
fn node_key_matches(key: &str, node: &str) -> bool {
    fn glob(pattern: &[&str], name: &[&str]) -> bool {
        match (pattern.first(), name.first()) {
            (None, None) => true,
            (Some(&"**"), _) => glob(&pattern[1..], name) || (!name.is_empty() && glob(pattern, &name[1..])),
            (Some(p), Some(n)) => (*p == "*" || p == n) && glob(&pattern[1..], &name[1..]),
            _ => false,
        }
    }
    let pattern: Vec<&str> = key.trim_start_matches('/').split('/').filter(|s| !s.is_empty()).collect();
    if pattern == ["**"] {
        return true;
    }
    let name: Vec<&str> = node.trim_start_matches('/').split('/').filter(|s| !s.is_empty()).collect();
    // A bare node (no namespace given) takes any namespace's key of its name; a key without a
    // leading '/' (`ff3d:`) names the node in any namespace; a key from the root ('/ff3d',
    // '/*', '/left/ff3d') is matched as rcl matches it.
    if !node.starts_with('/') {
        return pattern.last() == name.last() || pattern.last() == Some(&"*");
    }
    if !key.starts_with('/') && pattern.len() == 1 {
        return pattern.last() == name.last();
    }
    glob(&pattern, &name)
}

fn collect_parameter_blocks<'a>(node: &'a Yaml, node_name: &str, path: &mut Vec<String>, out: &mut Vec<&'a Yaml>) -> Result<(), String> {
    let Yaml::Hash(map) = node else { return Ok(()) };
    for (k, v) in map {
        let key = k.as_str().ok_or_else(|| format!("top-level key {k:?} is not a string"))?;
        if key == "ros__parameters" {
            let full = path.join("/");
            if node_key_matches(&full, node_name) {
                if !matches!(v, Yaml::Hash(_)) {
                    return Err(format!("'{full}: ros__parameters' is not a map"));
                }
                out.push(v);
            }
        } else if path.len() < 4 {
            path.push(key.trim_end_matches('/').to_string());
            collect_parameter_blocks(v, node_name, path, out)?;
            path.pop();
        }
    }
    Ok(())
}

/// Lists and maps nested deeper than this are refused: a params file has a few levels, and
/// yaml-rust2's loader (and the tree's drop) recurse once a level, so a crafted file of some
/// 40 000 levels would overflow the stack.
const MAX_YAML_DEPTH: usize = 64;

/// `YamlLoader::load_from_str` after a pass over the parser's events (a loop, no recursion)
/// that refuses nesting deeper than [`MAX_YAML_DEPTH`] and aliases (`*name`): the loader
/// copies the anchored node at each alias, so a chain of them nests or grows without bound
/// (ROS 2's own params parser refuses aliases too).
fn load_yaml(text: &str) -> Result<Vec<Yaml>, String> {
    let mut parser = yaml_rust2::parser::Parser::new_from_str(text);
    let mut depth = 0usize;
    loop {
        let (event, mark) = parser.next_token().map_err(|e| format!("not valid YAML: {e}"))?;
        match event {
            Event::Alias(_) => return Err(format!("YAML aliases (*name) are not supported in parameters (line {})", mark.line())),
            Event::SequenceStart(..) | Event::MappingStart(..) => {
                depth += 1;
                if depth > MAX_YAML_DEPTH {
                    return Err(format!("lists and maps nested more than {MAX_YAML_DEPTH} deep (line {})", mark.line()));
                }
            }
            Event::SequenceEnd | Event::MappingEnd => depth = depth.saturating_sub(1),
            Event::StreamEnd => break,
            _ => {}
        }
    }
    YamlLoader::load_from_str(text).map_err(|e| format!("not valid YAML: {e}"))
}

fn flatten(node: &Yaml, prefix: &str, out: &mut Vec<(String, ParamValue)>) -> Result<(), String> {
    let Yaml::Hash(map) = node else { return Err(format!("'{prefix}' is not a map")) };
    for (k, v) in map {
        let key = k.as_str().ok_or_else(|| format!("key {k:?} under '{prefix}' is not a string"))?;
        let name = if prefix.is_empty() { key.to_string() } else { format!("{prefix}.{key}") };
        match v {
            Yaml::Hash(_) => flatten(v, &name, out)?,
            _ => out.push((name.clone(), yaml_to_value(v).map_err(|e| format!("parameter '{name}': {e}"))?)),
        }
    }
    Ok(())
}

fn yaml_to_value(v: &Yaml) -> Result<ParamValue, String> {
    Ok(match v {
        Yaml::Boolean(b) => ParamValue::Bool(*b),
        Yaml::Integer(i) => ParamValue::Integer(*i),
        Yaml::Real(r) => ParamValue::Double(r.parse().map_err(|_| format!("'{r}' is not a number"))?),
        Yaml::String(s) => ParamValue::String(s.clone()),
        Yaml::Array(items) => {
            // ROS 2 parameters have no nested lists (and refusing them here bounds the recursion).
            if items.iter().any(|v| matches!(v, Yaml::Array(_) | Yaml::Hash(_))) {
                return Err("lists may hold numbers, strings or booleans, not lists or maps".into());
            }
            let values: Vec<ParamValue> = items.iter().map(yaml_to_value).collect::<Result<_, _>>()?;
            if values.iter().all(|v| matches!(v, ParamValue::Integer(_))) && !values.is_empty() {
                ParamValue::IntegerArray(values.iter().map(|v| if let ParamValue::Integer(i) = v { *i } else { 0 }).collect())
            } else if values.iter().all(|v| matches!(v, ParamValue::Integer(_) | ParamValue::Double(_))) {
                ParamValue::DoubleArray(values.iter().map(|v| f64::from_value(v).unwrap_or(f64::NAN)).collect())
            } else if values.iter().all(|v| matches!(v, ParamValue::String(_))) {
                ParamValue::StringArray(values.iter().map(|v| String::from_value(v).unwrap_or_default()).collect())
            } else if values.iter().all(|v| matches!(v, ParamValue::Bool(_))) {
                ParamValue::BoolArray(values.iter().map(|v| bool::from_value(v).unwrap_or_default()).collect())
            } else {
                return Err("lists must hold values of one type".into());
            }
        }
        Yaml::Null => return Err("has no value (null)".into()),
        other => return Err(format!("unsupported YAML value {other:?}")),
    })
}
