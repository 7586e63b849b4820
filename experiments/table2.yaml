# Table 2: scenario 4, N = 2, on the test suite: FISHER as the paper describes it (method=fisher),
# then MASAC trained on the cooperative, mixed and split rewards, 3 training seeds each; every run
# trained until its validation return stops improving, each evaluation published to results/table2.
#   python -m fisher_rl -cd experiments -cn table2 -m                        # all 12 jobs, 2 at a time
#   python -m fisher_rl -cd experiments -cn table2 -m method=fisher seed=0   # one column's seed
#   python experiments/evaluate_sweep.py multirun/table2/<time>               # stage=evaluate per MASAC job
#   python -m fisher_rl stage=report path=results/table2                      # the table, from the registry
# Variants (ours, named as such): method=fisher_nosn, fisher_noact, fisher_augmented, fisher_dagger.
# On a cluster: add hydra/launcher=submitit_slurm (README.md, "Running it").
defaults:
  - config
  - method: fisher
  - override hydra/launcher: two_cores
  - _self_

scenario: "4"
n_agents: 2

hydra:
  sweep:
    dir: multirun/table2/${now:%Y-%m-%d_%H-%M-%S}
    # the sweep axes only (all overrides of a job: <job>/.hydra/overrides.yaml); the override_dirname
    # of budget overrides can pass the 255-character limit of a file name
    subdir: ${hydra.job.num}_${hydra.runtime.choices.method}_n${n_agents}_seed${seed}
  sweeper:
    params:
      method: fisher,masac_cooperative,masac_mixed,masac_split
      seed: 0,1,2
