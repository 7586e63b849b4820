# Fig. 4: MADAC on scenario 1 with 1, 5 and 10 expert demonstrations (seed 0).
#   python -m fisher_rl -cd experiments -cn fig4 -m
#   python experiments/plot_training.py multirun/fig4 --out fig4.png
# The n_experts=10 job is the same run as fig3's method=madac,scenario=1,seed=0 job: to skip it,
# run `-m n_experts=1,5` and plot both sweeps (`plot_training.py multirun/fig4 <that fig3 job>`).
# Budget: experiments/method/madac.yaml (as Fig. 3).
defaults:
  - config
  - method: madac
  - override hydra/launcher: two_cores
  - _self_

# the recipes measured in docs/results.md collected from one training env
num_envs: 1

scenario: "1"

hydra:
  sweep:
    dir: multirun/fig4/${now:%Y-%m-%d_%H-%M-%S}
    # the sweep axes only (all overrides of a job: <job>/.hydra/overrides.yaml); the override_dirname
    # of budget overrides can pass the 255-character limit of a file name
    subdir: ${hydra.job.num}_${hydra.runtime.choices.method}_n_experts${n_experts}_seed${seed}
  sweeper:
    params:
      n_experts: 1,5,10
      seed: 0
