# @package _global_
# method=masac: multi-agent SAC on the env reward (the reward-engineering baseline of Table 2),
# trained as FISHER's MADAC step (method=fisher): 0.25 updates per frame, until its validation
# return stops improving (patience 6 evaluations, 8 episodes apart, min_delta 0.02, from episode 64
# and frame 190,000 on, so that it gets at least FISHER's env frames), with a frame cap of 600,000.
# The reward setting is the root `reward` (mixed by default); masac_<setting> fixes it.
defaults:
  - override /stage: masac

masac:
  algo:
    alpha_init: 0.1          # as FISHER's MADAC step
  experiment:
    episodes: 100000
    total_frames: 600000     # a cap only: patience ends the run
    utd: 0.25
    warmup_steps: 1000
    eval_interval: 8
    patience: 6
    min_delta: 0.02
    patience_after: 64   # episodes: the early flat part of the curve is not a plateau
    # and not before FISHER's env frames (stage 1 + dataset: 189,765 for seed 0): the baseline gets
    # at least FISHER's budget, however early its own curve flattens
    patience_after_frames: 190000
    checkpoint_interval: 8
    num_threads: 1
    progress: false
