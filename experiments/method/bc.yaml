# @package _global_
# method=bc (ours): behaviour cloning of the 10 demonstrations with MADAC's actor (stage=bc), no env
# frames; validated every 250 updates, kept at its best, stopped after 8 evaluations without a gain of
# 0.02 (from update 1000 on), 20,000 updates at most. Evaluated like MASAC (experiments/evaluate_sweep.py).
defaults:
  - override /stage: bc

bc:
  experiment:
    updates: 20000
    eval_interval: 250
    patience: 8
    min_delta: 0.02
    patience_after: 1000
    checkpoint_interval: 1000
    progress: false
    num_threads: 1
