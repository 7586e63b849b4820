# Table 2: scenario 4, N = 2: MASAC trained on the cooperative, mixed and split rewards vs FISHER
# (method=fisher_dagger, stage=pipeline: experts, MADAC and MAIGDT, each evaluated, then MAIGDT
# refined on 2 rounds of the expert's take-overs), seeds 0, 1, 2. Session 12: plain method=fisher
# keeps danger time 0 in 2 of 3 seeds on the version-2 expert, method=fisher_dagger in 3 of 3.
# FISHER first so that its three longest jobs start first (the joblib launcher takes jobs in order).
#   python -m fisher_rl -cd experiments -cn table2 -m
#   python experiments/evaluate_sweep.py multirun/table2/<time>          # stage=evaluate per MASAC job
#   python -m fisher_rl stage=report path=multirun/table2/<time>          # -> <time>/report/report.md
# Budgets: experiments/method/{masac,fisher,fisher_dagger}.yaml: MASAC and FISHER's MADAC 50,000 env frames each
# (0.25 updates per frame; a frame budget, as early episodes end within a few hundred steps when
# the target is lost; FISHER's MADAC with the BC warm start of docs/madac.md), FISHER's MAIGDT
# 3000 updates without action tokens, on the dataset and the experts (sessions 2-6: 2000, defaults); 10 evaluation episodes. Measured wall-clock per job: docs/results.md.
defaults:
  - config
  - method: fisher_dagger
  - override hydra/launcher: joblib
  - _self_

# the recipes measured in docs/results.md collected from one training env
num_envs: 1

scenario: "4"
n_agents: 2

hydra:
  launcher:
    n_jobs: 2
  sweep:
    dir: multirun/table2/${now:%Y-%m-%d_%H-%M-%S}
    # the sweep axes only (all overrides of a job: <job>/.hydra/overrides.yaml); the override_dirname
    # of budget overrides can pass the 255-character limit of a file name
    subdir: ${hydra.job.num}_${hydra.runtime.choices.method}_n${n_agents}_seed${seed}
  sweeper:
    params:
      method: fisher_dagger,masac_cooperative,masac_mixed,masac_split
      seed: 0,1,2
