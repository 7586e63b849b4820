# @package _global_
# stage=export [path=<file.mcap>]: an expert file or offline dataset as a Minari dataset and a
# D4RL-style .npz; without path, the expert file of this world. Its settings: export.*.
defaults:
  - /expert: default
  - /export: default
  - _self_

stage: export
