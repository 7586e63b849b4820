# Fig. 3: stage 1 on scenarios 1 and 2, MADAC vs MAIDAC vs GAIL + PPO, 10 expert demonstrations.
#   python -m fisher_rl -cd experiments -cn fig3 -m          # 6 jobs: 3 methods x scenarios 1, 2, seed 0
#   python -m fisher_rl -cd experiments -cn fig3_seeds -m    # 4 jobs: MADAC, GAIL on scenario 1, seeds 1, 2
#   python experiments/plot_training.py multirun/fig3 --out fig3.png
# Budgets: experiments/method/{madac,maidac,gail}.yaml (100 training episodes each; MADAC/MAIDAC
# 0.25 updates per frame); override any of them here, e.g. `madac.experiment.episodes=200`.
defaults:
  - config
  - method: madac
  - override hydra/launcher: two_cores
  - _self_

# the recipes measured in docs/results.md collected from one training env
num_envs: 1

n_experts: 10

hydra:
  sweep:
    dir: multirun/fig3/${now:%Y-%m-%d_%H-%M-%S}
    # the sweep axes only (all overrides of a job: <job>/.hydra/overrides.yaml); the override_dirname
    # of budget overrides can pass the 255-character limit of a file name
    subdir: ${hydra.job.num}_${hydra.runtime.choices.method}_scenario${scenario}_seed${seed}
  sweeper:
    params:
      method: madac,maidac,gail
      scenario: 1,2
      seed: 0
