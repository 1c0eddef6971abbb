# Parameters of the CanonNav planner node (ROS 2; the ROS 1 node takes the same names as ~private parameters).
# Every parameter, at its default; tests/ros/test_node_files.py keeps this file equal to canonnav.ros.params.
canonnav_planner:
  ros__parameters:
    image_topic: /camera/color/image_raw      # sensor_msgs/Image (CompressedImage with compressed: true)
    compressed: false
    camera_info_topic: /camera/color/camera_info
    odom_topic: /odom                         # nav_msgs/Odometry ("": TF's odom -> base frame only)
    goal_topic: /goal_pose                    # geometry_msgs/PoseStamped, any frame TF knows
    goal_xy: []                               # or a goal fixed in fixed_frame: [x, y] metres
    base_frame: ""                            # "": base_footprint if TF has it, else base_link
    base_height_m: 0.0                        # the base frame's height above the ground (0 for base_footprint)
    camera_frame: ""                          # "": the image's header.frame_id (an optical frame)
    camera_convention: optical                # optical (z fwd, x right, y down) or body (x fwd, y left, z up)
    fixed_frame: odom
    rectified: false                          # images from image_proc's image_rect: CameraInfo's P, no distortion
    rate_hz: 2.0                              # plans per second at most (0: as fast as the planner goes)
    max_age_s: 0.5                            # drop a plan done later than this after its image's stamp (0: never)
    tf_tolerance_s: 0.1
    model_dir: ""                             # "": the embedded default model
    providers: []                             # onnxruntime providers, in order of preference ([]: CPU)
    threads: 0                                # onnxruntime intra-op threads (0: its default)
    seed: -1                                  # -1: a random seed per plan; n: plan k uses n + k
    publish_image: true                       # ~/image, the frame with the plan drawn on it
