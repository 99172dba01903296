# GENERATED from the Param rows by `python -m puma_uncertainty.nodes.parameter_files`: edit the rows.
# Parameters of the uncertainty_estimator node (ros2 run puma_uncertainty uncertainty_estimator --ros-args --params-file config/uncertainty_estimator.yaml).
# Units SI; the sigma convention of docs/ARCHITECTURE.md. Descriptions and ranges: ros2 param describe /uncertainty_estimator <name>.
uncertainty_estimator:
  ros__parameters:
    # commanded tool velocity topic (of command_type)
    command_topic: "cmd_vel"
    # measured tool pose topic (of pose_type)
    pose_topic: "tool_pose"
    # frame of the commands and poses; others are ignored (empty: this one)
    frame_id: "base_link"
    # fit and publish every this many wall-clock seconds; 0 = only on ~/fit [0.0 .. 3600.0]
    auto_fit_period: 0.0
    # file keeping the samples across restarts (.npz); empty = none
    state_file: ""
    # save the samples this often (wall clock) when new ones came [s] [0.1 .. 3600.0]
    state_save_period: 10.0
    # type of the command topic (one of: geometry_msgs/msg/TwistStamped, geometry_msgs/msg/Twist)
    command_type: "geometry_msgs/msg/TwistStamped"
    # type of the pose topic (TFMessage: the frame_id -> tool_frame chain of /tf) (one of: geometry_msgs/msg/PoseWithCovarianceStamped, geometry_msgs/msg/PoseStamped, nav_msgs/msg/Odometry, tf2_msgs/msg/TFMessage, sensor_msgs/msg/JointState)
    pose_type: "geometry_msgs/msg/PoseWithCovarianceStamped"
    # tool frame in /tf, or tool link of urdf for JointState
    tool_frame: "tool0"
    # URDF path or known arm name, for JointState poses
    urdf: ""
    # radius step of the circles around each run's start [m] (paper: 1 in) [0.001 .. 1.0]
    circle_spacing: 0.0254
    # largest circle [m]; 0 = up to the longest run [0.0 .. 10.0]
    max_radius: 0.0
    # circles with fewer displacements are left out of the fits and tests [2 .. 1000000]
    min_samples: 10
    # chi-square test: reject at a distance above this confidence level [0.5 .. 0.999]
    confidence: 0.9
    # level of the reported intervals [0.5 .. 0.999]
    interval_level: 0.95
    # maximum-likelihood intervals (one of: profile, fisher)
    ml_interval: "profile"
    # chi-square bins; 0 = 2 n^(2/5) [0 .. 1000]
    chi2_bins: 0
    # a command stops acting this long after its stamp [s] (puma_sim's cmd_vel_timeout); 0 = never [0.0 .. 3600.0]
    command_timeout: 0.0
    # window before a run whose measurements give its start point [s] [0.001 .. 60.0]
    stationary_window: 0.5
    # measurements this soon after a motion are not stationary [s] [0.0 .. 60.0]
    settle_time: 0.0
    # contiguous commands within this angle form one run [rad] [1e-06 .. 1.0]
    direction_tolerance: 0.01
    # rest and motion from the stamps, or from the data too (robust to stamp jitter, drops and late commands) (one of: stamps, data)
    rest_detection: "stamps"
    # largest stamp error rest_detection data allows for [s] [0.0 .. 1.0]
    stamp_jitter: 0.02
