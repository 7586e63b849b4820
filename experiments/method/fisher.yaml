# @package _global_
# method=fisher: FISHER end to end (stage=pipeline: experts -> MADAC -> offline dataset -> MAIGDT
# -> evaluation of experts, MADAC and MAIGDT -> report), with the experiments' budgets: MADAC as
# method=madac, the dataset as `stage=dataset`'s defaults, MAIGDT as method=maigdt. The step
# artefacts (checkpoints, metrics.json, evaluation.json) stay inside the job's directory, so that
# `stage=report path=<multirun dir>` finds the evaluations. Re-running a sweep into the same
# hydra.sweep.dir reuses completed steps and continues a killed one from its checkpoint.
defaults:
  - override /stage: pipeline

discriminator: null
stage:
  work_dir: ${hydra:runtime.output_dir}/pipeline
  madac:
    algo:
      episodes: 1000         # the budget is total_frames, as MASAC's (see table2.yaml)
      total_frames: 50000
      utd: 0.25
      warmup_steps: 1000
      eval_interval: 10
      eval_episodes: 1
      checkpoint_interval: 25
      progress: false
  dataset:
    episodes: 40
    noise_levels: [0.0, 0.2, 0.5, 1.0]
  maigdt:
    algo:
      updates: 800
      warmup_steps: 100
      eval_interval: 250
      checkpoint_interval: 500
      progress: false
  evaluate:
    episodes: 10             # as experiments/evaluate_sweep.py gives the MASAC baselines
