# @package _global_
# method=masac: multi-agent SAC on the env reward (the reward-engineering baseline of Table 2), as
# many training episodes and updates per frame as FISHER's MADAC step (method=fisher). The reward
# setting is the root `reward` (mixed by default); masac_<setting> fixes it.
defaults:
  - override /stage: masac

discriminator: null
stage:
  algo:
    episodes: 1000           # the budget is total_frames (early episodes end quickly when the target is lost)
    total_frames: 50000      # = FISHER's MADAC; Table 2: 12 jobs, 2 at a time, about 2 h on 2 cores
    utd: 0.25
    alpha_init: 0.1          # as FISHER's MADAC step
    warmup_steps: 1000
    eval_interval: 10
    checkpoint_interval: 25
    progress: false
