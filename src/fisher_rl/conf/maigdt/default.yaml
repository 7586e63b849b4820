# maigdt.*: FISHER stage 2's settings, alone (stage=maigdt) and in the pipeline (stage=pipeline),
# spelled the same in both. Schema and defaults: fisher_rl.stages.maigdt.MAIGDTStageConfig,
# hyperparameters under algo (fisher_rl.algos.maigdt.MAIGDTConfig, sized for a CPU).
# Multi-task: `python -m fisher_rl stage=maigdt scenario=2 maigdt.tasks=[2,2ccw]`; in the pipeline
# the data paths are the upstream steps' files.
defaults:
  - schema
  - _self_

algo:
  eval_episodes: 4
