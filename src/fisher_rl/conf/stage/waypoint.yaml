# @package _global_
# stage=waypoint: SAC for the sim2sim expert's single-AUV point-reaching policy (the paper's
# sim2sim step 2). Its settings: waypoint.*.
defaults:
  - /waypoint: default
  - _self_

stage: waypoint
