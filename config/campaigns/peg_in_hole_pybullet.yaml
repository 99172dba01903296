# The peg-in-hole half of the validation sweep (issue 23, item 3): the 2-D model's predicted success
# of each plan against the pybullet world, at settings chosen on the model's predictions alone.
#   puma-uncertainty campaign peg_in_hole_pybullet [--ros-check K]
# A trial is the one the ROS path runs (protocols/peg_in_hole.py PegTrial: the plan's directions
# open loop on puma_sim's fixture, one aimed move each, ended by puma_sim's guard on the damper's
# stick) on puma_sim in the worker's process (transport/in_process.py InProcessSim), its start and
# noise drawn from its own seed; about 0.3 s of CPU a trial.  The prediction is the 2-D model's on
# the scene the tool's axis meets (the fixture's C-space: the obstacle's convex corners rounded by
# the tool radius, PlaneMap.configuration_space).  plane_scale 0.08 m per plan unit: at PlaneMap's
# 0.05 the tool (10 mm radius, 0.2 units) is as wide as the pocket's lip (0.4 units) and the
# fixture would lose it (PlaneMap.fixture_polygon refuses).
# The points: both geometries, each at the paper's belief and noise (sigma_0 0.1, sigma_m
# sqrt(0.03)) and at a worse robot (sigma_0 0.2, sigma_m 0.25); every plan at every point (eq. 8's,
# the executed-optimal one searched from it, and straight at the goal), so that the predictions
# spread over 0.30 .. 0.99 (docs/VALIDATION.md).
description: >
  The validation sweep of the peg-in-hole plans: the notch (the paper's) and the pocket, each at two
  beliefs and control noises, x the eq. 8, executed-optimal and straight plans, 1,000 pybullet trials
  per cell, start and noise drawn from each trial's seed.
experiment: peg_in_hole
seed: 1992
trials: 1000
chunk: 25
settings:
  simulator: pybullet
  plane_scale: 0.08
points:                   # sigma_0 [plan units], sigma_m [units^(1/2)]
  - {geometry: notch, sigma_0: 0.1, sigma_m: 0.17320508075688773}
  - {geometry: notch, sigma_0: 0.2, sigma_m: 0.25}
  - {geometry: pocket, sigma_0: 0.1, sigma_m: 0.17320508075688773}
  - {geometry: pocket, sigma_0: 0.2, sigma_m: 0.25}
grid:
  plan: [optimised, executed, straight]
small:
  trials: 4
  chunk: 2
  settings:
    simulator: pybullet
    plane_scale: 0.08
    n_predict: 20000
    n_samples: 2000
  points:
    - {geometry: notch, sigma_0: 0.1, sigma_m: 0.17320508075688773}
  grid:
    plan: [straight]
