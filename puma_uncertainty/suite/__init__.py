"""The suite: the runner, one module per step, node processes and the results directory."""
