# Fig. 6: multi-task stage 2 on scenario 2 clockwise and counter-clockwise: one MAIGDT (and one
# CQL) model trained on the union of both tasks' datasets and evaluated on each, seed 0.
# Needs <paths.data>/madac_scenario2_n2.mcap and madac_scenario2ccw_n2.mcap (experiments/README.md).
#   python -m fisher_rl -cd experiments -cn fig6 -m
#   python experiments/plot_training.py multirun/fig6 --out fig6.png   # rows: tasks, columns: AUVs
# Budgets: experiments/method/{maigdt,cql}.yaml (as Fig. 5).
defaults:
  - config
  - method: maigdt
  - override hydra/launcher: two_cores
  - _self_

# the recipes measured in docs/results.md collected from one training env
num_envs: 1

scenario: "2"
# both tasks in one model; each job runs one of the two stages and reads its own key
maigdt:
  tasks: ["2", "2ccw"]
cql:
  tasks: ["2", "2ccw"]

hydra:
  sweep:
    dir: multirun/fig6/${now:%Y-%m-%d_%H-%M-%S}
    # the sweep axes only (all overrides of a job: <job>/.hydra/overrides.yaml); the override_dirname
    # of budget overrides can pass the 255-character limit of a file name
    subdir: ${hydra.job.num}_${hydra.runtime.choices.method}_seed${seed}
  sweeper:
    params:
      method: maigdt,cql
      seed: 0
