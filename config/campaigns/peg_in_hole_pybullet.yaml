# Peg-in-hole plans on the pybullet simulator, in process: the trial the ROS path runs
# (protocols/peg_in_hole.py PegTrial: the plan's directions open loop against puma_sim's fixture)
# on puma_sim in the worker's process (transport/in_process.py InProcessSim), about 0.25 s a trial.
#   puma-uncertainty campaign peg_in_hole_pybullet [--ros-check K]
# The prediction is the 2-D model's on the scene the tool's axis meets (the fixture's C-space: the
# obstacle's convex corners rounded by the tool radius, PlaneMap.configuration_space); each trial's
# start is drawn from its own seed, puma_sim reset with it.  plane_scale 0.08 m per plan unit: at
# PlaneMap's 0.05 the tool (10 mm radius, 0.2 units) is as wide as the pocket's lip (0.4 units) and
# the fixture would lose it (PlaneMap.fixture_polygon refuses).
description: >
  The optimised plan and the straight baseline on pybullet, the notch (the paper's) and the
  pocket at two beliefs each, 150 trials per plan and setting, start and noise drawn from each
  trial's seed.
experiment: peg_in_hole
seed: 1992
trials: 150
chunk: 10
settings:
  simulator: pybullet
  plane_scale: 0.08
grid:
  geometry: [notch, pocket]
  sigma_0: [0.05, 0.1]
  plan: [optimised, straight]
small:
  trials: 4
  chunk: 2
  settings:
    simulator: pybullet
    n_predict: 20000
    n_samples: 2000
  grid:
    geometry: [notch]
    sigma_0: [0.1]
    plan: [straight]
