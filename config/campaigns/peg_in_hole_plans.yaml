# Peg-in-hole plans (issue 16): a plan's predicted success against 2-D compliant trials.
#   puma-uncertainty campaign peg_in_hole_plans
# Geometries of peg_in_hole/paper_setting.py (notch: the paper's Fig. 8; pocket: ours), beliefs
# sigma_0 [m] about the start; the model otherwise the paper's (sigma_m = sqrt(0.03), v = dt = 1,
# mu = 0.6).  The prediction: 100,000 Monte Carlo samples of the model (its standard error <= 0.0016).
description: >
  The optimised plan and the straight-to-goal baseline on the notch and the pocket at three beliefs,
  1,000 trials per plan and setting.
experiment: peg_in_hole
seed: 1992
trials: 1000
chunk: 250
grid:
  geometry: [notch, pocket]
  sigma_0: [0.05, 0.1, 0.2]
  plan: [optimised, straight]
small:
  trials: 40
  chunk: 20
  settings:
    n_predict: 20000
    n_samples: 2000
  grid:
    geometry: [notch]
    plan: [optimised, straight]
