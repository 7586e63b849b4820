# @package _global_
# method=maigdt: FISHER stage 2, offline MAIGDT on the stage-1 dataset(s)
# (<paths.data>/madac_scenario<task>_n<N>.mcap, made by `stage=dataset`), CPU-sized:
# the stage default of 5000 updates (~18 min on an idle core at the measured ~0.19 s per update).
defaults:
  - override /stage: maigdt

maigdt:
  algo:
    warmup_steps: 1000
  experiment:
    updates: 5000            # the stage default (≈ 18 min on an idle core, 23 min on a loaded one)
    eval_interval: 250       # updates between evaluations (the curves' points)
    checkpoint_interval: 500
    progress: false
