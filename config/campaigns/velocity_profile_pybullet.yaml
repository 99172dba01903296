# The velocity-profile half of the validation sweep (issue 23, item 3): the planners' predicted
# Psi{S} against the pybullet world, at settings chosen on the model's predictions alone.
#   puma-uncertainty campaign velocity_profile_pybullet [--ros-check K]
# A trial is the one the ROS path runs (protocols/velocity_profile.py run_trial, puma_sim's guarded
# move) on puma_sim in the worker's process (transport/in_process.py InProcessSim, compliant mode),
# the table's height re-drawn from each trial's seed, stopped once decided (early_stop); about
# 0.075 s of CPU a trial.  The impact model is planner.yaml's, calibrated through ROS with the same
# guarded move (at sigma_m 0).
# The points: a half fraction of the 2^4 design control noise sigma_m (0.001; puma_sim's default
# 0.003) x tau_max x sigma_w0 x f_max (f_max's level the product of the other three's), so each
# value of each factor meets each value of every other twice; both planners at every point (their
# profiles differ: the optimiser's lasts 2.3 to 6.7 s, the step-by-step one's 1.8 to 2.5 s).  The
# predicted Psi{S} lie in 0.31 .. 0.94 (docs/VALIDATION.md).  2,000 trials per cell: at 1,000 the
# issue's 0.03 is 1.9 standard errors of a rate near 0.5, and a model without any error would leave
# some cell of 16 outside it about half of the time (7 % at 2,000).
description: >
  The validation sweep of the velocity profile: 8 settings of sigma_m, tau_max, sigma_w0 and f_max
  x the optimised and the step-by-step planner, 2,000 pybullet trials per cell, the table's height
  and the control noise drawn from each trial's seed; the contact threshold (2 N) and target force
  (5 N) of the impact model's calibration.
experiment: velocity_profile
seed: 7
trials: 2000
chunk: 50
settings:
  simulator: pybullet
  hold_time: 0.1          # [s] the peak comes within ~50 ms of the contact
points:                   # sigma_m [m^(1/2)], tau_max [s], sigma_w0 [m], f_max [N]
  - {sigma_m: 0.001, tau_max: 1.5, sigma_w0: 0.008, f_max: 12.0}
  - {sigma_m: 0.001, tau_max: 1.5, sigma_w0: 0.015, f_max: 18.0}
  - {sigma_m: 0.001, tau_max: 2.0, sigma_w0: 0.008, f_max: 18.0}
  - {sigma_m: 0.001, tau_max: 2.0, sigma_w0: 0.015, f_max: 12.0}
  - {sigma_m: 0.003, tau_max: 1.5, sigma_w0: 0.008, f_max: 18.0}
  - {sigma_m: 0.003, tau_max: 1.5, sigma_w0: 0.015, f_max: 12.0}
  - {sigma_m: 0.003, tau_max: 2.0, sigma_w0: 0.008, f_max: 12.0}
  - {sigma_m: 0.003, tau_max: 2.0, sigma_w0: 0.015, f_max: 18.0}
grid:
  planner: [optimised, step_by_step]
small:
  trials: 4
  chunk: 2
  points:
    - {sigma_m: 0.001, tau_max: 1.5, sigma_w0: 0.008, f_max: 12.0}
