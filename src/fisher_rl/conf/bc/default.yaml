# bc.*: behaviour cloning of the demonstrations with MADAC's actor. Schema and defaults:
# fisher_rl.stages.bc.BCStageConfig (hyperparameters and loop under algo: fisher_rl.algos.bc.BCConfig),
# e.g. python -m fisher_rl stage=bc scenario=4 bc.experiment.updates=5000
defaults:
  - schema
  - _self_
