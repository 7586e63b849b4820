# @package _global_
# stage=maigdt: FISHER stage 2 (offline MAIGDT on the stage-1 dataset; no reward function).
# Its settings: maigdt.* (conf/maigdt/default.yaml), and expert.* for the tasks' expert files.
defaults:
  - /expert: default
  - /maigdt: default
  - _self_

stage: maigdt
