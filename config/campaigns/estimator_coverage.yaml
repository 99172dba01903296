# The estimator's coverage (issue 16): do its 95 % intervals cover the injected sigma_c, sigma_m?
#   puma-uncertainty campaign estimator_coverage
# A trial is one core-level run of the control-uncertainty protocol (the paper's 720 lines at
# 25 Hz) fitted by maximum likelihood; its events: the sigma_c interval covers the injected
# sigma_c, the sigma_m interval the injected sigma_m.  Predicted: 0.95 each.
description: >
  Coverage of the maximum-likelihood 95 % intervals over 200 seeds at two settings.
experiment: estimator_coverage
seed: 1992
trials: 200
chunk: 10
grid:
  sigma_c: [0.000254]           # [m]
  sigma_m: [0.0014, 0.003]      # [m^(1/2)]
small:
  trials: 24
  chunk: 6
  settings:
    n_directions: 8
    n_runs: 3
    n_places: 1
  grid:
    sigma_m: [0.0014]
