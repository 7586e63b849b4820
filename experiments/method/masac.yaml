# @package _global_
# method=masac: multi-agent SAC on the env reward (the reward-engineering baseline of Table 2),
# trained as FISHER's MADAC step (method=fisher): 0.25 updates per frame, until its validation
# return stops improving (patience 6 evaluations, 8 episodes apart, min_delta 0.02, from episode 64
# and frame 123,584 on), with a frame cap of 600,000, above FISHER's stage 1 + dataset at every
# measured length. The reward setting is
# the root `reward` (mixed by default); masac_<setting> fixes it.
defaults:
  - override /stage: masac

masac:
  algo:
    episodes: 100000
    total_frames: 600000     # a cap only: patience ends the run
    utd: 0.25
    alpha_init: 0.1          # as FISHER's MADAC step
    warmup_steps: 1000
    eval_interval: 8
    patience: 6
    min_delta: 0.02
    patience_after: 64   # episodes: the early flat part of the curve is not a plateau
    # and 64 full-length episodes of scenario 4 (1,931 steps) in env frames: while a policy loses
    # the target early its episodes are short, and 64 of them can end within 55 k frames
    patience_after_frames: 123584
    checkpoint_interval: 8
    num_threads: 1
    progress: false
