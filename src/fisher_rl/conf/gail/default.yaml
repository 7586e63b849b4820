# gail.*: the GAIL + PPO baseline of FISHER stage 1 (ikostrikov's, centralised discriminator).
# Schema and defaults: fisher_rl.stages.gail.GAILStageConfig, hyperparameters under algo
# (fisher_rl.algos.gail.GAILConfig, the paper's training defaults).
defaults:
  - schema
  - _self_

algo:
  discriminator: ${discriminator}   # the root `discriminator`: set that one
