# The local launcher of every sweep here: joblib, two jobs at a time (one thread each fills the
# two cores). On a cluster, hydra/launcher=submitit_slurm replaces it whole.
defaults:
  - joblib
  - _self_

n_jobs: 2
