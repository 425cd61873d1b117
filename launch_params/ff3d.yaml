# ff3d parameters, in ROS 2 params-file form. Every ff3d subcommand but play and echo reads this file;
# `--param key:=value` overrides a value; unknown keys and wrong types are errors.
# `ff3d params` lists every parameter with its current value and meaning.
ff3d:
  ros__parameters:
    topics:
      lidar: /livox/lidar                   # Lidar point cloud (sensor_msgs/PointCloud2) in the Lidar frame
      image: /camera/color/image_raw        # camera image (sensor_msgs/Image: rgb8, bgr8, rgba8, bgra8, mono8); image_transport's base topic
      image_transport: raw                  # 'raw', or 'compressed': sensor_msgs/CompressedImage (JPEG, PNG) on image + /compressed
      image_rectified: false                # true for a rectified image topic (image_rect, image_rect_color): projected with CameraInfo's P, no distortion
      camera_info: /camera/color/camera_info  # intrinsics (sensor_msgs/CameraInfo) of the image topic
      camera_pose: /camera_pose             # camera optical frame pose in the base frame (geometry_msgs/PoseStamped)
      tf_static: /tf_static                 # static transforms (tf2_msgs/TFMessage): source of the Lidar-camera extrinsic
      colored_points: ~/colored_points      # output: coloured cloud (sensor_msgs/PointCloud2, packed float32 rgb); ~/ is the node's name
      detections: ~/detections              # output: this scan's detections (vision_msgs/Detection3DArray, camera optical frame)
      fruits: ~/fruits                      # output: the global fruit map (ff3d_msgs/FruitArray, base frame)
      markers: ~/markers                    # output: RViz markers (visualization_msgs/MarkerArray): the fruits and the NBV arrow, every map update
      obstacle_markers: ~/obstacle_markers  # output: the obstacle Gaussians as RViz markers (visualization_msgs/MarkerArray, 2-sigma ellipsoids), see markers below
      nbv_goal: ~/nbv_goal                  # output: next camera pose for the arm (geometry_msgs/PoseStamped, base frame)
      nbv: ~/nbv                            # output: the plan behind the goal (ff3d_msgs/NextBestView, with the UR5 joint solution)
      diagnostics: /diagnostics             # output: per-stage latency, queue depth and drop counters (diagnostic_msgs/DiagnosticArray)
      ground_truth: /ff3d/ground_truth      # simulator ground truth per scan (ff3d_msgs/FruitArray, base frame)
    node:
      name: ff3d                            # node name (also the ~/ of output topics); -r __node:= overrides it
      namespace: /                          # node namespace; -r __ns:= overrides it
      sensor_qos_reliable: false            # subscribe to sensor topics reliably (true) or best effort as ROS sensor-data QoS (false)
      sensor_qos_depth: 5                   # history depth (keep last) of the sensor subscriptions
      queue_depth: 2                        # synchronized scans waiting for the worker at most; a newer scan replaces the oldest (latest wins), counted as dropped
      log_interval_s: 5.0                   # the same warning is logged at most once per this interval, s
      diagnostics_period_s: 1.0             # how often diagnostics are published, s
    frames:
      base: base_link                       # robot base frame (UR5 base); the fruit map lives here; camera poses must be in it
      camera: camera_color_optical_frame    # camera optical frame (z forward, x right, y down) when the image and CameraInfo name none
      lidar: lidar_link                     # Lidar frame, looked up on /tf_static for the extrinsic
    extrinsic:
      source: tf_static                     # 'tf_static' (the topic; the values below until it arrives) or 'param' (below only)
      translation: [0.0, 0.0, 0.0]          # T_camera_lidar translation [x, y, z], m: Lidar origin in the camera optical frame
      rotation: [0.0, 0.0, 0.0, 1.0]        # T_camera_lidar rotation, unit quaternion [x, y, z, w]
    sync:
      slop_s: 0.05                          # largest stamp difference between a cloud and its image or pose, s
      max_pending: 8                        # clouds waiting for their image or pose at most; older ones are dropped and counted
      require_pose: false                   # drop clouds without a pose within the slop (true), or colour them in the camera frame (false)
    detect:
      weights: models/ff3d_compact.safetensors  # detector weight file (safetensors; model config in its metadata)
      executor: auto                        # auto (a hardware GPU through wgpu when there is one, else the CPU), gpu (any wgpu adapter, software ones included) or cpu
      score_threshold: 0.2                  # detections scoring below this (sigmoid(cls) x sigmoid(centerness)) in a grid-shift pass are not kept; the passes are fused by their mean score, so with grid_shifts 2 a fruit one pass found is reported at half its score (it may be below this); 0.2 was the best-F1 threshold (IoU 0.25, two passes) of the earlier models on the validation set; the shipped model's is 0.18 there (F1 0.896, ff3d eval)
      iou_threshold: 0.25                   # axis-aligned 3D NMS: drop a detection overlapping a better one by more than this IoU
      pre_nms: 1000                         # candidates kept per head level before NMS
      grid_shifts: 2                        # test-time grid shifts: passes over each scan (1, 2, 4 or 8), the points shifted by half the finest head spacing, boxes fused; N passes cost N times the latency
      accumulate_scans: 1                   # scans from one camera pose detected together: the detector runs once per this many consecutive scans (sooner when the camera moves) on their merged cloud; 1 detects every scan alone
      window_timeout_s: 1.0                 # an open window is detected once no scan has joined it for this long (s); a scan stamped more than this after the window's last starts a new one
      max_points: 1000000                   # clouds with more coloured points are thinned evenly to this many before detection (bounds latency and memory)
      max_range_m: 10.0                     # points farther than this from the camera are not detected (counted): the detector's cost follows the space its points span; 0 = every point, m
    refine:
      enabled: true                         # fit a sphere to the Lidar returns through and around each detection and each map fruit (all views that detected it); the fit replaces the network's centre and diameter where some view saw the fruit whole enough
      range_noise_m: 0.02                   # Lidar range noise, standard deviation, m (Livox Mid-70 specification)
      centre_prior_m: 0.01                  # the detector's centre scatter per axis: the fit's prior, m
      diameter_prior_m: 0.01                # the detector's diameter scatter: the fit's prior, m
      min_red_ratio: 0.45                   # returns with R / (R + G) at least this may be fruit (red and yellow apples; green leaves are below 0.4); 0: every colour alike
      min_saturation: 0.42                  # returns with HSV saturation (max - min) / max below this are not fruit: bark, stems and soil are brown but dull (~0.37), apples vivid (0.46 and more); 0: off
      uncoloured_fruit_prior: 0.25          # chance that a return the camera did not see, on a ray the fitted sphere covers, is the fruit's rather than something in front (at 0.5 fits grew onto leaves the fruit hides from the camera)
      leaf_gap_sigmas: 2.0                  # how far behind the fitted sphere's surface (range-noise sigmas) a return of another colour may lie and still count as in front of it (a leaf pressed against the fruit); shrinks towards the rim with the incidence's cosine
      fill_radius_mrad: 4.0                 # an uncoloured return takes the colour 80 % of the coloured returns within this angle of its ray agree on (mrad); 0: off
      min_visible: 0.15                     # a fit is trusted when in some view at least this share of the rays the sphere covers see fruit-coloured returns on its surface
      max_diameter_change_m: 0.025          # a fit whose diameter differs from the detections' by more is not trusted (a sphere shrunk onto a patch of the fruit's surface), m
      min_points: 15                        # returns the fitted sphere must explain; with fewer the detection stays as the network gave it
    map:
      merge: fusion                         # how a detection joins its map fruit: fusion averages, weighted by score x visibility (lower centre error in the trials); nms keeps the more confident (the paper)
      refined_weight: 10.0                  # fusion weight of a sphere-fitted detection against a network box of the same score and visibility (about their precisions' ratio)
      merge_iou: 0.2                        # a detection matches a map fruit when their boxes (cubes of the diameters, base_link) overlap by more than this IoU
      min_observations: 1                   # a map fruit is reported (fruit map, markers, scores) once this many scans detected it; before, a candidate the planner still looks at, and no fit's neighbour (2 suits an arm holding each pose for several scans)
      crop_box_m: []                        # region of interest in the base frame, [x_min, y_min, z_min, x_max, y_max, z_max] m: detections centred outside it are not mapped (the soil, fallen fruit, the next row), and counted; []: every detection is mapped
    obstacles:
      voxel_size_m: 0.04                    # obstacle voxel edge: one Gaussian per voxel of non-fruit points, m
      min_points: 6                         # voxels with fewer points give no Gaussian
      min_scale_m: 0.004                    # Gaussian standard deviations floored at this so flat leaf patches stay non-degenerate, m
      fruit_margin_m: 0.01                  # points within a detected fruit's radius plus this belong to the fruit, not the obstacles, m
      max_range_m: 0.0                      # returns farther than this from the Lidar give no obstacle (counted); 0 = every return; on a robot e.g. 3.0, m
    markers:
      publish_obstacles: true               # publish the obstacle Gaussians on topics.obstacle_markers (false: one array deleting them, then none)
      obstacle_period_s: 1.0                # obstacle markers at most once per this much scan time (by the stamps; the node's largest message), at once after a map reset or a stamp jump back; 0 = every map update, s
    nbv:
      model: paper                          # information gain: paper (sum of 1 - I, I normalised by the Gaussian count) or beer_lambert (sum of exp(-k * un-normalised I))
      extinction_per_m: 100.0               # Beer-Lambert k: extinction per metre at a Gaussian's centre, 1/m
      occlusion_threshold_m: 0.01           # a fruit stays under-observed until a view saw it with un-normalised occlusion (sum of integrals) below this, m
      current_view_in_frame: false          # true: the current camera's clear line takes a fruit out of the under-observed set only when the fruit is in its image
      skip_fitted: false                    # true: a fruit whose sphere fit is trusted (refine.*) leaves the under-observed set too, its returns having fixed its centre and size; false: the occlusion test alone (the paper; in the trials the two are level)
      iterations: 12                        # gradient-ascent iterations per start (Algorithm 1's iteration threshold)
      starts: 5                             # starts sampled on the view sphere, besides the current camera position
      view_distance_m: 1.1                  # radius of the start sphere around the under-observed fruits (at least min_target_distance_m), m
      trust_region_m: 0.05                  # initial trust-region radius of a step, m
      min_step_m: 0.002                     # a start stops when its trust region shrinks below this, m
      reach_min_m: 0.3                      # camera at least this far from the UR5 shoulder joint, m
      reach_max_m: 0.8                      # camera at most this far from the UR5 shoulder joint, m
      standoff_m: 0.12                      # camera at least this far from every obstacle Gaussian and fruit, m
      min_target_distance_m: 1.0            # camera at least this far from the under-observed fruits' centroid, so the view still covers the canopy, m
      height_min_m: 0.0                     # lowest camera height in base_link, m
      height_max_m: 0.9                     # highest camera height in base_link, m
      cull_sigma: 5.0                       # Gaussians farther than this many standard deviations from a ray are skipped (error below exp(-k^2/2) each)
      frame_term: false                     # true: a target's gain counts only as far as it lies inside the camera frame at the candidate pose (needs CameraInfo); false: the paper's gain, blind to the frame
      frame_edge: 0.9                       # with frame_term: a target's gain is halved this fraction of the way from the image centre to its edge (1 = on the edge); full up to 0.1 less, none from 0.1 more
      view_novelty: 0.0                     # 0..1 (not in the paper): each target's gain weighted by 1 - w + w x prod over the earlier views that detected it of (1 - cos angle)/2, the angle at the fruit between the candidate camera and that view; 0: the paper's gain
      camera_in_tool0_translation: [0.0, -0.06, 0.03]  # T_tool0_camera translation, m: where the camera optical frame sits on the UR5 flange
      camera_in_tool0_rotation: [0.0, 0.0, 0.0, 1.0]   # T_tool0_camera rotation, unit quaternion [x, y, z, w]
    colorize:
      min_depth_m: 0.05                     # points nearer than this along the optical axis count as behind the camera, m
      depth_tolerance_m: 0.08               # occlusion test: deeper than the nearest surface around the pixel by more than this = hidden, m (~4x Lidar range noise; at 0.05 a quarter of an apple's own returns were hidden)
      depth_tolerance_ratio: 0.02           # occlusion test: extra tolerance per metre of depth (fraction of the nearer depth)
      zbuffer_cell_px: 3                    # occlusion test z-buffer cell, pixels: about the spacing of projected Lidar points
      occlusion_test: true                  # run the Lidar-camera parallax occlusion test (disable only to measure its effect)
      output_frame: base                    # frame of the coloured cloud: 'base' (when a camera pose matched; else camera) or 'camera'
