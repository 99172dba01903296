# Velocity profiles on the pybullet simulator, in process: the trial the ROS path runs
# (protocols/velocity_profile.py run_trial, puma_sim's guarded move) on puma_sim in the worker's
# process (transport/in_process.py InProcessSim, compliant mode), about 0.15 s a trial.
#   puma-uncertainty campaign velocity_profile_pybullet [--ros-check K]
# The impact model is planner.yaml's, calibrated through ROS with the same guarded move.
description: >
  The planners' profiles run on pybullet in process over tau_max x f_max, the table's height
  re-drawn from each trial's seed; the contact threshold (2 N) and target force (5 N) of the
  impact model's calibration.
experiment: velocity_profile
seed: 7
trials: 250
chunk: 25
settings:
  simulator: pybullet
  sigma_m: 0.001     # [m^(1/2)]
  hold_time: 0.1     # [s] the peak comes within ~50 ms of the contact
grid:
  tau_max: [1.5, 2.0]     # [s]
  f_max: [14.0, 20.0]     # [N]
  planner: [optimised, step_by_step]
small:
  trials: 4
  chunk: 2
  grid:
    tau_max: [1.5]
    f_max: [14.0]
    planner: [optimised, step_by_step]
