# @package _global_
# stage=gail: the GAIL + PPO baseline of FISHER stage 1. Its settings: gail.* (conf/gail/default.yaml).
defaults:
  - /expert: default
  - /gail: default
  - _self_

stage: gail
