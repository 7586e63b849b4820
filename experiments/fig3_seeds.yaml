# Fig. 3, extra seeds: MADAC and GAIL + PPO on scenario 1 with seeds 1 and 2 (seed 0 is in the
# fig3 sweep; MAIDAC and scenario 2 keep one seed). Same budgets as fig3.
#   python -m fisher_rl -cd experiments -cn fig3_seeds -m
defaults:
  - fig3
  - _self_

# the recipes measured in docs/results.md collected from one training env
num_envs: 1

hydra:
  sweep:
    dir: multirun/fig3/${now:%Y-%m-%d_%H-%M-%S}_seeds
  sweeper:
    params:
      method: madac,gail
      scenario: 1
      seed: 1,2
