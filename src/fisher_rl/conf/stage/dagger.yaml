# @package _global_
# stage=dagger: DAgger (the learner drives, the sim2sim expert labels every state it reaches).
# Its settings: dagger.* (conf/dagger/default.yaml), and expert.* for the shared expert file.
defaults:
  - /expert: default
  - /dagger: default
  - _self_

stage: dagger
