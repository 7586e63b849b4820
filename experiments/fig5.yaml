# Fig. 5: stage 2 on scenario 1, MAIGDT vs CQL, seeds 0, 1, 2, on the stage-1 dataset
# <paths.data>/madac_scenario1_n2.mcap. Make that dataset first from fig3's MADAC scenario-1
# seed-0 checkpoint (see experiments/README.md):
#   python -m fisher_rl stage=dataset scenario=1 dataset.checkpoint=<fig3 job>/checkpoint.pt
#   python -m fisher_rl -cd experiments -cn fig5 -m
#   python experiments/plot_training.py multirun/fig5 --out fig5.png     # one panel per AUV
# Budgets: experiments/method/{maigdt,cql}.yaml (MAIGDT 2000 updates; CQL 3x128, batch 128,
# 4 sampled actions, 3000 updates).
defaults:
  - config
  - method: maigdt
  - override hydra/launcher: two_cores
  - _self_

# the recipes measured in docs/results.md collected from one training env
num_envs: 1

scenario: "1"

hydra:
  sweep:
    dir: multirun/fig5/${now:%Y-%m-%d_%H-%M-%S}
    # the sweep axes only (all overrides of a job: <job>/.hydra/overrides.yaml); the override_dirname
    # of budget overrides can pass the 255-character limit of a file name
    subdir: ${hydra.job.num}_${hydra.runtime.choices.method}_seed${seed}
  sweeper:
    params:
      method: maigdt,cql
      seed: 0,1,2
