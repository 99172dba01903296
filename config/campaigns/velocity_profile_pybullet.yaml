# Velocity profiles on the pybullet simulator, in process (PumaSimulation, compliant mode): the
# ROS-free trial protocol of experiments/velocity_profile.py run_sim_trial, about 0.6 s a trial.
#   puma-uncertainty campaign velocity_profile_pybullet
# The impact model is planner.yaml's, calibrated through ROS with puma_sim's guarded move; the
# in-process protocol reacts at its own control tick instead (a cell that misses is a finding).
description: >
  The planners' profiles run on pybullet in process, table height re-drawn from each trial's seed.
experiment: velocity_profile
seed: 7
trials: 200
chunk: 10
settings:
  simulator: pybullet
  sigma_m: 0.001
  tau_max: 1.2
  f_max: 14.0
  target_force: 3.0
  contact_threshold: 1.0
  hold_time: 0.2
grid:
  planner: [dp, step_by_step]
small:
  trials: 4
  chunk: 2
  grid:
    planner: [dp]
