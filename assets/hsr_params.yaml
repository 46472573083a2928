# activetrack on the real Toyota HSR (ROS 2 Jazzy). Every key is optional; these are the defaults.
# Use: activetrack run --ros --params assets/hsr_params.yaml
# Topic names from Toyota's ROS 2 packages (see shared/reference/hsr_ros2.md).
activetrack:
  ros__parameters:
    node_name: activetrack
    topics:
      cmd_vel: /omni_base_controller/cmd_vel            # Foxy robots: /omni_base_controller/command_velocity
      odometry: /omni_base_controller/wheel_odom       # newer bringups: /switched_odom; Gazebo: /odom
      joint_states: /joint_states
      head_trajectory: /head_trajectory_controller/joint_trajectory
      rgb: /head_rgbd_sensor/rgb/image_rect_color
      rgb_info: /head_rgbd_sensor/rgb/camera_info
      depth: /head_rgbd_sensor/depth_registered/image_rect_raw   # 16UC1 mm (32FC1 m also accepted)
      depth_info: /head_rgbd_sensor/depth_registered/camera_info
      scan: /scan                                      # "" to ignore the laser
      ground_truth: ""                                 # fake HSR only
      stop: /activetrack/stop                          # std_msgs/Bool: true = stop, false = resume ("" = none)
    frames:
      map: map
      odom: odom
      base: base_footprint
      camera: head_rgbd_sensor_rgb_frame
    joints:
      pan: head_pan_joint
      tilt: head_tilt_joint
    qos:
      sensor_depth: 5
      cmd_vel_reliability: best_effort                  # the base subscribes with SensorDataQoS
      cmd_vel_depth: 1
      head_reliability: reliable
      head_depth: 1
    sync:
      image_slop_s: 0.05                               # RGB vs registered depth
      state_slop_s: 0.15                               # odometry / joint states vs image
      queue_size: 10
    command:
      rate_hz: 20.0                                    # the base zeroes velocity after 0.5 s without cmd_vel
      hold_s: 0.4
      zero_repeats: 3
      head_min_duration_s: 0.2
      head_epsilon: 0.005
      head_republish_s: 1.0
    liveness:
      startup_wait_s: 3.0
      warn_period_s: 5.0
    state_topics:                                      # the tracker's state for rviz2 / Foxglove (no TF published)
      enabled: true
      namespace: /activetrack                          # <namespace>/estimate, particles, markers, context_belief, action
      frame_id: ""                                     # "" = frames.odom, the frame the tracker works in
      rate_hz: 10.0                                    # at most this often, from the newest cycle
      fov_depth_m: 1.0                                 # drawn depth of the FOV cones (display only)
    detector:
      kind: aruco                                      # aruco | onnx | color | none
      depth_window: 0.5
      min_depth: 0.1
      aruco:
        dictionary: DICT_4X4_50
        target_id: 0
        targets: []                                    # several targets: [[cup, 3], [keys, 7]] (name, marker id)
        person_ids: []
        object_ids: []
      onnx:                                            # used when kind: onnx
        model_path: ""                                 # your YOLOv5/YOLOv8 .onnx file
        class_names: []                                # e.g. the 80 COCO names, in model order
        target_class: ""                               # e.g. cup
        targets: []                                    # several targets: [[cup, cup], [phone, cell phone]]
        person_class: person
        object_classes: []
        input_size: 640
        layout: auto
        score_threshold: 0.4
        nms_threshold: 0.45
    map_from_odom: [0.0, 0.0, 0.0]                     # (x, y, yaw) of odom in map
    world: ""                                          # "" = empty floor of world_bounds
    world_bounds: [-10.0, 10.0, -10.0, 10.0]
    resize_to_config: true
