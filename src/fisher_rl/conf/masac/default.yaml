# masac.*: multi-agent SAC on the env reward; the root `reward` picks the setting. Schema and
# defaults: fisher_rl.stages.masac.MASACStageConfig (hyperparameters under algo: MASACConfig, the
# SAC part of MADAC's).
defaults:
  - schema
  - _self_
