# The estimator's coverage on the pybullet world (issue 23, item 4): do the maximum-likelihood 95 %
# intervals of the suite's estimator cover the sigma_c, sigma_m injected into puma_sim?
#   puma-uncertainty campaign estimator_coverage_pybullet [--ros-check K]
# A trial is the control step's protocol at a smaller size (16 directions x 3 runs at the inner
# place: 48 lines, 92 s of simulated time, about 3.7 s of CPU) on puma_sim in the worker's
# process with the control step's simulator settings (tool_pose at 50 Hz, the velocity reached in
# one control period), from a reset seeded by the trial's seed; the runs are cut and fitted by the
# suite's estimator (estimation.merge, the estimator node's parameter file).  At this size the
# intervals' median half-widths are 17 % (sigma_c) and 22 % (sigma_m) of the injected values at
# sigma_m 1.4e-3, 41 % and 17 % at 3e-3 (1,000 core-level runs of the same protocol at 50 Hz,
# which covered 0.950 and 0.949, 0.949 and 0.942).
description: >
  Coverage of the maximum-likelihood 95 % intervals on puma_sim in process, 200 seeds at each of
  two control noises (the paper's sensor noise), 48 lines a seed.
experiment: estimator_coverage
seed: 1992
trials: 200
chunk: 4
settings:
  simulator: pybullet
  rate: 50.0              # [Hz] the control step's tool_pose rate (protocols.control_lines.POSE_RATE)
  n_directions: 16
  n_runs: 3
  n_places: 1
grid:
  sigma_c: [0.000254]           # [m]
  sigma_m: [0.0014, 0.003]      # [m^(1/2)]
small:
  trials: 4
  chunk: 2
  settings:
    simulator: pybullet
    rate: 50.0
    n_directions: 16       # a circle needs 10 displacements (the estimator's min_samples)
    n_runs: 1
    n_places: 1
  grid:
    sigma_m: [0.0014]
