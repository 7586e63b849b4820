# @package _global_
# method=cql: the CQL offline baseline of stage 2 on the same dataset(s) as method=maigdt,
# CPU-sized (the stage defaults, 3x256 nets, batch 256, 10 sampled actions, take ~0.5 s per
# update on one core): 3x128 nets, batch 128, 4 sampled actions per kind, 3000 updates.
defaults:
  - override /stage: cql

cql:
  algo:
    hidden: 128
    num_random: 4
  experiment:
    updates: 3000
    batch_size: 128
    eval_interval: 250       # as method=maigdt, so the curves share their x points
    checkpoint_interval: 1000
    progress: false
