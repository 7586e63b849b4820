# @package _global_
# method=maigdt: FISHER stage 2, offline MAIGDT on the stage-1 dataset(s)
# (<paths.data>/madac_scenario<task>_n<N>.mcap, made by `stage=dataset`), CPU-sized:
# ~2000 updates (~15 min on one core at the measured ~0.45 s per update).
defaults:
  - override /stage: maigdt

discriminator: null
stage:
  algo:
    updates: 2000
    warmup_steps: 200        # linear lr warm-up (the stage default 1000 is half of this budget)
    eval_interval: 250       # updates between evaluations (the curves' points)
    checkpoint_interval: 500
    progress: false
