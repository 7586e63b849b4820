# @package _global_
# stage=bc: behaviour cloning on the expert demonstrations (the imitation baseline, no env frames).
# Its settings: bc.* (conf/bc/default.yaml), and expert.* for the shared expert file.
defaults:
  - /expert: default
  - /bc: default
  - _self_

stage: bc
