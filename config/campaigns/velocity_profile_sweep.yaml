# Velocity-profile sweep (issue 16): each planner's predicted Psi{S} against core-level trials.
#   puma-uncertainty campaign velocity_profile_sweep [--workers N] [--scheduler tcp://HOST:PORT]
# Settings not given are the planner node's (config/planner.yaml); the tool starts 0.10 m above
# the nominal table top.  Every cell's trial i shares its seed (common random numbers).
description: >
  Velocity profiles over tau_max x f_max x sigma_w0 (12 settings, predicted Psi{S} of the global
  programme between 0.3 and 0.95), the global programme, the paper's step-by-step and the best
  constant speed, 1,000 core-level trials per planner and setting.
experiment: velocity_profile
seed: 1992
trials: 1000
chunk: 250
settings:
  simulator: core
  sigma_m: 0.001          # [m^(1/2)]
grid:
  tau_max: [4.0, 5.0, 6.0]      # [s]
  f_max: [8.0, 12.0]            # [N]
  sigma_w0: [0.02, 0.03]        # [m]
  planner: [optimised, step_by_step, constant]
small:
  trials: 40
  chunk: 10
  grid:
    tau_max: [5.0]
    f_max: [8.0, 12.0]
    planner: [optimised, constant]
