# GENERATED from the Param rows by `python -m puma_uncertainty.nodes.parameter_files`: edit the rows.
# Parameters of the planner node (ros2 run puma_uncertainty planner --ros-args --params-file config/planner.yaml).
# Units SI; the sigma convention of docs/ARCHITECTURE.md. Descriptions and ranges: ros2 param describe /planner <name>.
planner:
  ros__parameters:
    # largest time from the start to the contact [s] [0.0 .. 10000.0]
    velocity_profile.tau_max: 6.0
    # largest allowed peak contact force [N] [0.0 .. 100000.0]
    velocity_profile.f_max: 20.0
    # force held after the contact [N] (< f_max) [0.0 .. 100000.0]
    velocity_profile.target_force: 5.0
    # largest tool speed along the approach [m/s] [0.0001 .. 10.0]
    velocity_profile.v_max: 0.25
    # largest tool acceleration along the approach [m/s^2] [0.001 .. 100.0]
    velocity_profile.a_max: 1.0
    # position step of the plan [m] [1e-05 .. 0.1]
    velocity_profile.resolution: 0.001
    # the path runs this many contact std devs past the goal [-] [0.0 .. 20.0]
    velocity_profile.overshoot_sigmas: 5.0
    # environment: std dev of the obstacle position where it was sensed [m] [0.0 .. 10.0]
    velocity_profile.sigma_w0: 0.01
    # environment: noise growth [m^(1/2)], variance += sigma_w^2 per m [0.0 .. 10.0]
    velocity_profile.sigma_w: 0.0
    # distance from where the obstacle was sensed to the goal [m]; < 0: sensed from the start pose [-1.0 .. 100.0]
    velocity_profile.sensed_distance: -1.0
    # robot: start-pose std dev [m] until an estimate arrives [0.0 .. 1.0]
    velocity_profile.sigma_c: 0.0
    # robot: control noise [m^(1/2)] until an estimate arrives [0.0 .. 1.0]
    velocity_profile.sigma_m: 0.0
    # Impact model F_peak = gain v + offset + (noise + noise_slope v) N(0, 1) [N], v [m/s]: calibrated
    # on puma_sim in process (transport.in_process: the node's trial outcomes, one seed per trial):
    # 280 impacts (40 at each of 0.02, 0.035, 0.05, 0.065, 0.08, 0.1, 0.12 m/s; config/puma_sim.yaml,
    # compliant, table height scattered by 1 mm, sigma_m 0; its wrist sensor sampled at the control
    # ticks) of the velocity-profile trial (contact threshold 2 N, hold 5 N, puma_sim's guard reacting
    # 20 ms of sim time after the tripping sample), Gaussian maximum likelihood
    # (velocity_profile.impact.calibrate).  Scatter ratio (rms of the standardized residuals): 1.000 on
    # the fit, 1.070 on 120 held-out impacts (40 at each of 0.0275, 0.0575, 0.09 m/s).  Reproduce (about
    # 1 min; --ros: through the node, the same impacts):
    #   ./dev exec python -m puma_uncertainty.suite.calibrate_impact 40 40
    # Held-out speeds: test/test_velocity_profile_calibration.py.  The coefficients are the node's defaults
    # (ros/velocity_profile_server.py); after a change, write this file again and refresh the cached sweep:
    #   ./dev exec python -m puma_uncertainty.nodes.parameter_files
    #   ./dev exec python -m puma_uncertainty.suite.vp_sweep
    # impact model: peak force per impact speed [N s/m] (sqrt(k m_eff)) [1e-06 .. 10000000.0]
    velocity_profile.impact_gain: 757.4
    # impact model: peak force at zero speed [N] [-10000.0 .. 10000.0]
    velocity_profile.impact_offset: -0.07
    # impact model: std dev of the peak force at zero speed [N] [0.0 .. 10000.0]
    velocity_profile.impact_noise: 0.0
    # impact model: growth of that std dev with speed [N s/m] [0.0 .. 10000000.0]
    velocity_profile.impact_noise_slope: 38.8
    # planner: optimised (search with an upper bound) or step_by_step (the paper's rule) (one of: optimised, step_by_step)
    velocity_profile.method: "optimised"
    # the frame of requests and plans
    velocity_profile.frame_id: "base_link"
    # success map: position bins [1 .. 4000]
    velocity_profile.map_columns: 200
    # success map: velocity bins [1 .. 4000]
    velocity_profile.map_rows: 100
    # obstacles + goal edge: a built-in name (notch, pocket), a YAML string or the path of a YAML file (see peg_in_hole/geometry.py)
    peg_in_hole.geometry: "notch"
    # friction coefficient mu [-] of the compliant contact [0.0 .. 100.0]
    peg_in_hole.mu: 0.6
    # speed of every move [m/s] (the paper's v = 1) [1e-09 .. 1000000.0]
    peg_in_hole.v: 1.0
    # duration of every move [s] (the paper's dt = 1) [1e-09 .. 1000000.0]
    peg_in_hole.dt: 1.0
    # initial position std sigma_t [m] (the paper's sigma = 0.1) [1e-09 .. 1000.0]
    peg_in_hole.sigma_c: 0.1
    # control noise [m^(1/2)]: variance sigma_m^2 v dt per move (the paper's sigma^m = 0.03 is sqrt(0.03) here) [0.0 .. 1000.0]
    peg_in_hole.sigma_m: 0.17320508075688773
    # Monte-Carlo samples per direction decision [10 .. 10000000]
    peg_in_hole.n_samples: 10000
    # seed of the common random numbers [0 .. 2147483647]
    peg_in_hole.seed: 0
    # Psi estimator (ring: the fast analytic-in-phi sampler; sampling: plain CRN sampler; paper: eq. 13; guarded: whole-guarded-move criterion) (one of: ring, sampling, paper, guarded)
    peg_in_hole.estimator: "ring"
    # directions of the global grid over [-pi, pi) [8 .. 3600]
    peg_in_hole.n_grid: 72
    # moves of a plan at most [1 .. 100]
    peg_in_hole.max_steps: 6
    # plan criterion (executed: the whole plan's executed success probability, optimised over the directions; eq8: the paper's per-step eq. 8, the reference) (one of: executed, eq8)
    peg_in_hole.planner: "executed"
    # trials of the common-random-number estimate of a plan's executed success probability (planner executed) [100 .. 1000000]
    peg_in_hole.executed_samples: 2000
