# planner parameters (docs: puma_uncertainty/nodes/planner.py,
# puma_uncertainty/ros/velocity_profile_server.py, puma_uncertainty/ros/peg_in_hole_server.py).
# ros2 run puma_uncertainty planner --ros-args --params-file <this file>
planner:
  ros__parameters:
    velocity_profile.tau_max: 6.0          # [s] contact within this time from the start
    velocity_profile.f_max: 20.0           # [N] peak contact force at most
    velocity_profile.target_force: 5.0     # [N] held after contact (< f_max)
    velocity_profile.v_max: 0.25           # [m/s]
    velocity_profile.a_max: 1.0            # [m/s^2]
    velocity_profile.resolution: 0.001     # [m] position step
    velocity_profile.overshoot_sigmas: 5.0 # path runs this many contact std devs past the goal
    velocity_profile.sigma_w0: 0.01        # [m] obstacle position std dev where it was sensed
    velocity_profile.sigma_w: 0.0          # [m^(1/2)] environment noise growth
    velocity_profile.sensed_distance: -1.0 # [m] sensed point -> goal; < 0: sensed from the start pose
    velocity_profile.sigma_c: 0.0          # [m] until uncertainty/estimate arrives
    velocity_profile.sigma_m: 0.0          # [m^(1/2)] until uncertainty/estimate arrives
    # Impact model F_peak = gain v + offset + (noise + noise_slope v) N(0, 1) [N], v [m/s]: calibrated
    # through the node: 56 impacts (8 at each of 0.02, 0.035, 0.05, 0.065, 0.08, 0.1, 0.12 m/s) of
    # puma_sim (config/puma_sim.yaml, compliant, as fast as possible, table height scattered by
    # 1 mm, sigma_m 0; its wrist sensor sampled at the control ticks) driven by
    # clients/velocity_profile.py (contact threshold 2 N, hold 5 N, puma_sim's guard
    # reacting 20 ms of sim time after the tripping sample), heteroscedastic least squares
    # (velocity_profile.impact.calibrate).  Reproduce:
    #   ./dev exec python -m puma_uncertainty.suite.calibrate_impact 8
    # Held-out speeds: test/test_experiments_velocity_profile_ros.py.
    velocity_profile.impact_gain: 758.9       # [N s/m]
    velocity_profile.impact_offset: -0.23     # [N]
    velocity_profile.impact_noise: 0.00       # [N]
    velocity_profile.impact_noise_slope: 40.5 # [N s/m]
    velocity_profile.method: dp            # dp | step_by_step
    velocity_profile.frame_id: base_link
    velocity_profile.map_columns: 200
    velocity_profile.map_rows: 100
