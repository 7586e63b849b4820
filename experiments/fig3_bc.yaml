# Fig. 3, our addition: MADAC with the behaviour-cloning warm start (method=madac_bc, as FISHER's
# Table 2 runs use it) on scenario 1, seeds 0, 1, 2, beside the paper's MADAC and GAIL + PPO of
# the fig3 / fig3_seeds sweeps. Same budgets as fig3.
#   python -m fisher_rl -cd experiments -cn fig3_bc -m
#   python experiments/plot_training.py multirun/fig3 multirun/fig3_bc --out fig3_bc.png
defaults:
  - fig3
  - override method: madac_bc
  - _self_

# the recipes measured in docs/results.md collected from one training env
num_envs: 1

hydra:
  sweep:
    dir: multirun/fig3_bc/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    params:
      method: madac_bc
      scenario: 1
      seed: 0,1,2
