# maigdt.*: FISHER stage 2 (MAIGDT), alone (stage=maigdt) or as the pipeline's step. Schema and
# defaults: fisher_rl.stages.maigdt.MAIGDTStageConfig: the algorithm's under algo
# (fisher_rl.algos.maigdt.MAIGDTConfig), the run's under experiment (updates, validation,
# checkpoints), its data (tasks, datasets, expert files) beside them.
defaults:
  - schema
  - _self_
