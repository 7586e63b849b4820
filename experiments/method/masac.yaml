# @package _global_
# method=masac: multi-agent SAC on the env reward (the reward-engineering baseline of Table 2), as
# many training episodes and updates per frame as FISHER's MADAC step (method=fisher). The reward
# setting is the root `reward` (mixed by default); masac_<setting> fixes it.
defaults:
  - override /stage: masac

discriminator: null
stage:
  algo:
    episodes: 100
    utd: 0.25
    warmup_steps: 1000
    eval_interval: 10
    eval_episodes: 1
    checkpoint_interval: 25
    progress: false
