# rollout.*: the hand-written pursuit policy (the APF field on privileged world state).
# Schema and defaults: fisher_rl.stages.rollout.RolloutStageConfig.
defaults:
  - schema
  - _self_
