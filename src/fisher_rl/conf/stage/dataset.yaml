# @package _global_
# stage=dataset dataset.checkpoint=<stage-1 checkpoint.pt>: roll the policy out and write the
# offline dataset for stage 2 (MCAP, TED layout). Its settings: dataset.* (conf/dataset/default.yaml).
defaults:
  - /expert: default
  - /dataset: default
  - _self_

stage: dataset
