# @package _global_
# stage=rollout: the hand-written pursuit policy in a scenario; prints the six indicators and
# saves a trajectory plot in the run directory. Its settings: rollout.*.
defaults:
  - /rollout: default
  - _self_

stage: rollout
