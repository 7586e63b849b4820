# export.*: what stage=export writes (Minari dataset id and root, the D4RL-style .npz). Schema
# and defaults: fisher_rl.stages.export.ExportStageConfig.
defaults:
  - schema
  - _self_
