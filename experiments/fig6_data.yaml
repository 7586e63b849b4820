# Fig. 6's CCW stage-1 run: MADAC on scenario 2ccw (10 experts, seed 0; the CW run is fig3's
# method=madac,scenario=2,seed=0 job). Its checkpoint gives <paths.data>/madac_scenario2ccw_n2.mcap:
#   python -m fisher_rl -cd experiments -cn fig6_data -m
#   python -m fisher_rl stage=dataset scenario=2ccw dataset.checkpoint=<this job>/checkpoint.pt
defaults:
  - config
  - method: madac
  - override hydra/launcher: two_cores
  - _self_

# the recipes measured in docs/results.md collected from one training env
num_envs: 1

scenario: 2ccw
n_experts: 10

hydra:
  sweep:
    dir: multirun/fig6_data/${now:%Y-%m-%d_%H-%M-%S}
    # the sweep axes only (all overrides of a job: <job>/.hydra/overrides.yaml); the override_dirname
    # of budget overrides can pass the 255-character limit of a file name
    subdir: ${hydra.job.num}_${hydra.runtime.choices.method}_scenario${scenario}_seed${seed}
  sweeper:
    params:
      seed: 0
