# GENERATED from the Param rows by `python -m puma_uncertainty.nodes.parameter_files`: edit the rows.
# Parameters of the puma_sim node (ros2 run puma_uncertainty puma_sim --ros-args --params-file config/puma_sim.yaml).
# Units SI; the sigma convention of docs/ARCHITECTURE.md. Descriptions and ranges: ros2 param describe /puma_sim <name>.
# The values are the PUMA-560's (robot: puma560); for another robot leave home, sensed_point and the fixtures out: their defaults follow the arm.
puma_sim:
  ros__parameters:
    # the arm: puma560 (urdf/puma560.urdf), an arm of the example-robot-data package (ur5, ur10, panda) or a path to a URDF
    robot: "puma560"
    # the URDF's base link, mounted at the origin ('': the arm's own, or the URDF's root)
    base_link: ""
    # the arm's flange link ('': the arm's own, or link 'flange' of a URDF)
    flange_link: ""
    # the tool tip link whose pose is tool_pose ('': tool0)
    tool_link: ""
    # the fixed joint carrying the wrist force/torque sensor ('': ft_sensor_joint; a URDF without one gets the standard sensor and tool on its flange)
    sensor_joint: ""
    # physics steps per simulated second [Hz] [100.0 .. 10000.0]
    physics_rate: 1000.0
    # resolved-rate control and noise steps per second [Hz]; must divide physics_rate [10.0 .. 10000.0]
    control_rate: 250.0
    # rate of tool_pose, wrist_wrench and their ground truth [Hz, sim time]; must divide physics_rate [1.0 .. 10000.0]
    publish_rate: 100.0
    # rate of joint_states and ground_truth/joint_states [Hz, sim time]; must divide physics_rate [1.0 .. 10000.0]
    joint_state_rate: 100.0
    # rate of /clock [Hz, sim time]; must divide physics_rate [1.0 .. 10000.0]
    clock_rate: 100.0
    # simulated seconds per wall second; 0 = as fast as possible [0.0 .. 1000.0]
    real_time_factor: 1.0
    # start with the simulation paused (resume with ~/set_paused false)
    start_paused: false
    # open the pybullet GUI instead of DIRECT
    gui: false
    # random seed (-1: from the OS); same seed + same commands = identical output; a change restarts the streams at the next ~/reset [-1 .. 2147483647]
    seed: 0
    # home joint configuration [rad] (tool pointing down; default: the arm's); at the next ~/reset
    home: [0.0, 0.7853981633974483, -3.141592653589793, 0.0, -0.7853981633974483, 0.0]
    # frame of cmd_vel and tool_pose: the arm's base link (whatever its URDF calls it, e.g. panda_link0)
    base_frame: "base_link"
    # sensor noise std dev of the measured tool position, per axis [m] [0.0 .. 1.0]
    sigma_c: 0.0002
    # sensor noise std dev of the measured tool orientation, per axis [rad] [0.0 .. 1.0]
    sigma_c_orientation: 0.0
    # grid step the measured tool position is rounded to [m] (0: none; the paper's mouse pad: 1.778e-4) [0.0 .. 0.1]
    quantization: 0.0
    # wrench noise std dev of the forces [N] [0.0 .. 100.0]
    sigma_force: 0.1
    # wrench noise std dev of the torques [N m] [0.0 .. 10.0]
    sigma_torque: 0.005
    # control noise of eq. 1 [m^(1/2)]: variance sigma_m^2 per metre of commanded path, per axis [0.0 .. 1.0]
    sigma_m: 0.003
    # control noise: eq. 1 SDE (a Brownian path in the commanded path length), aimed (eq. 7: each cmd_vel runs with an error drawn when it takes effect, the same variance at its end; the compliant damper acts on it) or the classical uniform velocity cone with the same second moment at cone_reference_length (one of: sde, aimed, uniform_cone)
    noise_model: "sde"
    # factor of the control noise along each base-frame axis x, y, z (0 .. 1; [1, 1, 0]: a planar task's motion keeps to its plane, as its 2-D model's does)
    noise_axes: [1.0, 1.0, 1.0]
    # path length where the cone's lateral variance equals sigma_m^2 L [m] [0.0001 .. 10.0]
    cone_reference_length: 0.127
    # environment: offset std dev of a fixture at the sensed point [m]; at the next ~/reset [0.0 .. 1.0]
    sigma_w0: 0.0
    # environment: sigma_w of eq. 5 at the sensed point [m^(1/2)]; at the next ~/reset [0.0 .. 1.0]
    sigma_w: 0.0
    # environment: growth of sigma_w per metre from the sensed point [m^(-1/2)] (0: constant sigma_w); at the next ~/reset [0.0 .. 100.0]
    sigma_w_slope: 0.0
    # environment: where the world was last sensed [m] (default: the arm's home tool tip); at the next ~/reset
    sensed_point: [0.5963, -0.15005, 0.4679]
    # generalized damper: the command corrected by the contact force (admittance), sliding or sticking per the friction cone
    compliant: false
    # generalized damper admittance A [m/(N s)] [1e-06 .. 1.0]
    admittance: 0.001
    # Coulomb friction mu of the fixtures [0.0 .. 5.0]
    friction_coefficient: 0.3
    # contact stiffness per contact point [N/m] [100.0 .. 100000000.0]
    contact_stiffness: 50000.0
    # contact damping per contact point [N s/m] [0.0 .. 100000.0]
    contact_damping: 50.0
    # a cmd_vel holds this long after its stamp [s, sim time] [0.001 .. 3600.0]
    cmd_vel_timeout: 0.5
    # tool speed limit; faster commands are scaled down [m/s] [0.0001 .. 2.0]
    max_tool_speed: 0.5
    # tool angular speed limit [rad/s] [0.0001 .. 10.0]
    max_tool_angular_speed: 1.0
    # the set-point generator reaches a commanded velocity with at most this acceleration, so that the arm tracks q^m exactly [m/s^2] [0.001 .. 100.0]
    max_tool_acceleration: 5.0
    # likewise for the angular velocity [rad/s^2] [0.001 .. 1000.0]
    max_tool_angular_acceleration: 20.0
    # guarded move: react to a contact in the controller, in simulation time (re-armed by ~/reset and by any guard_* change; trips once)
    guard_enabled: false
    # what trips the guard: force (a wrist_wrench over guard_force) or stick (compliant: the damper holding the tool stuck in the friction cone for guard_stick_time, the guarded compliant move's termination) (one of: force, stick)
    guard_on: "force"
    # guard_on stick: how long the damper must stick [s, sim time] [0.001 .. 10.0]
    guard_stick_time: 0.02
    # the guard trips on the first wrist_wrench whose measured force.z (ft_sensor frame) exceeds this plus the bias [N] [-10000.0 .. 10000.0]
    guard_force: 0.0
    # the bias: the mean measured force.z of the first this many wrist_wrench messages after arming (0: none; they cannot trip it) [0 .. 100000]
    guard_bias_samples: 0
    # from the tripping wrench to the reaction [s, sim time] [0.0 .. 10.0]
    guard_delay: 0.02
    # tool velocity commanded at the reaction, base frame [m/s] (queued commands after it are dropped; held like a cmd_vel)
    guard_velocity: [0.0, 0.0, 0.0]
    # the table (at the next ~/reset; fixture defaults follow the arm's home tool tip, off for a URDF path)
    table_enabled: true
    # height of the table top [m] [-1.0 .. 2.0]
    table_height: 0.3679
    # table extents x, y, thickness [m]
    table_size: [0.7, 1.2, 0.05]
    # table centre x, y [m]
    table_position: [0.65, 0.0]
    # the block on the table, for impact and pressing (at the next ~/reset)
    block_enabled: true
    # block extents x, y, height [m] (it stands on the table top)
    block_size: [0.1, 0.1, 0.05]
    # block centre x, y [m]
    block_position: [0.85, -0.15]
    # the peg-in-hole fixture: a polygon extruded up from the table top (at the next ~/reset)
    hole_enabled: true
    # peg-in-hole polygon x0, y0, x1, y1, ... in its frame [m] (simple; the default is a block with a notch opening to -y)
    hole_polygon: [-0.1, -0.05, -0.015, -0.05, -0.015, 0.0, 0.015, 0.0, 0.015, -0.05, 0.1, -0.05, 0.1, 0.05, -0.1, 0.05]
    # height of the peg-in-hole fixture above the table top [m] [0.001 .. 1.0]
    hole_height: 0.15
    # origin x, y of the polygon frame [m]
    hole_position: [0.6, 0.25]
    # rotation of the polygon frame about z [rad] [-3.141592653589793 .. 3.141592653589793]
    hole_yaw: 0.0
