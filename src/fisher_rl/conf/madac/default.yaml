# madac.*: FISHER stage 1's settings, alone (stage=madac) and in the pipeline (stage=pipeline),
# spelled the same in both. Schema and defaults: fisher_rl.stages.madac.MADACStageConfig,
# hyperparameters under algo (fisher_rl.algos.madac.MADACConfig: the paper's constants and training
# defaults); paper-sized recipes: experiments/method/.
defaults:
  - schema
  - _self_

algo:
  discriminator: ${discriminator}   # the root `discriminator` (MADAC | MAIDAC): set that one
