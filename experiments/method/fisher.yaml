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
      checkpoint_interval: 10   # a policy snapshot every 10 episodes: the dataset rolls out 3 of them
      progress: false
      num_threads: 1         # the sweeps run 2 jobs at a time on 2 cores (make run's pipeline uses 2)
      # behaviour cloning from the 10 expert episodes (docs/madac.md): 2000 actor-only steps, then
      # a BC term x mean|Q| in SAC's actor loss. Without it MADAC reached 0.15-0.49 on scenario 4
      # in these 50,000 frames; with it 1.00 at episode 10.
      bc_pretrain_updates: 2000
      bc_weight: 0.4
  dataset:
    episodes: 40
    noise_levels: [0.0, 0.2, 0.5, 1.0]
  maigdt:
    algo:
      updates: 2000
      warmup_steps: 200
      eval_interval: 500
      checkpoint_interval: 500
      num_threads: 1
      progress: false
  evaluate:
    episodes: 10             # as experiments/evaluate_sweep.py gives the MASAC baselines
