# @package _global_
# method=gail: the GAIL + PPO baseline of stage 1 (centralised discriminator), with as many
# training episodes as method=madac.
defaults:
  - override /stage: gail

gail:
  experiment:
    episodes: 100
    eval_interval: 10
    checkpoint_interval: 25
    progress: false
