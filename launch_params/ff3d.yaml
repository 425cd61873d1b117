# ff3d parameters, in ROS 2 params-file form. Every ff3d subcommand reads this file;
# `--param key:=value` overrides a value; unknown keys and wrong types are errors.
# `ff3d params` lists every parameter with its current value and meaning.
ff3d:
  ros__parameters:
    topics:
      lidar: /livox/lidar                   # Lidar point cloud (sensor_msgs/PointCloud2) in the Lidar frame
      image: /camera/color/image_raw        # camera image (sensor_msgs/Image: rgb8, bgr8, rgba8, bgra8, mono8)
      camera_info: /camera/color/camera_info  # intrinsics (sensor_msgs/CameraInfo) of the image topic
      camera_pose: /camera_pose             # camera optical frame pose in the base frame (geometry_msgs/PoseStamped)
      tf_static: /tf_static                 # static transforms (tf2_msgs/TFMessage): source of the Lidar-camera extrinsic
      colored_points: /ff3d/colored_points  # output: coloured cloud (sensor_msgs/PointCloud2, packed float32 rgb)
      ground_truth: /ff3d/ground_truth      # simulator ground truth per scan (ff3d_msgs/FruitArray, base frame)
    frames:
      base: base_link                       # robot base frame (UR5 base); the fruit map lives here
      camera: camera_color_optical_frame    # camera optical frame (z forward, x right, y down)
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
      score_threshold: 0.3                  # detections scoring below this (sigmoid(cls) x sigmoid(centerness)) are not reported
      iou_threshold: 0.25                   # axis-aligned 3D NMS: drop a detection overlapping a better one by more than this IoU
      pre_nms: 1000                         # candidates kept per head level before NMS
    colorize:
      min_depth_m: 0.05                     # points nearer than this along the optical axis count as behind the camera, m
      depth_tolerance_m: 0.05               # occlusion test: deeper than the nearest surface around the pixel by more than this = hidden, m (~2.5x Lidar range noise)
      depth_tolerance_ratio: 0.02           # occlusion test: extra tolerance per metre of depth (fraction of the nearer depth)
      zbuffer_cell_px: 3                    # occlusion test z-buffer cell, pixels: about the spacing of projected Lidar points
      occlusion_test: true                  # run the Lidar-camera parallax occlusion test (disable only to measure its effect)
      output_frame: base                    # frame of the coloured cloud: 'base' (when a camera pose matched; else camera) or 'camera'
