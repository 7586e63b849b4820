# Table 2, extension to larger swarms: FISHER (method=fisher_dagger6: table2.yaml's fisher_dagger with 6 refinement
# rounds instead of 2) on scenario 4 with N = 3 and 4, seed 0
# (add seeds with `-m seed=0,1,2`; MASAC baselines with `method=fisher_dagger6,masac_cooperative,...`).
# Session 15, expert version 4, seed 0: with 2 rounds (1 h 01 min, both N at once) N = 3 had danger time 0,
# N = 4 5.36 s; with 6 rounds both 0 (docs/results.md "Session 15"; `-m method=fisher_dagger` for 2 rounds).
#   python -m fisher_rl -cd experiments -cn table2_extension -m
#   python -m fisher_rl stage=report path=multirun/table2_extension/<time> stage.group=true   # one table per N
defaults:
  - table2
  - _self_

# the recipes measured in docs/results.md collected from one training env
num_envs: 1

hydra:
  sweep:
    dir: multirun/table2_extension/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    params:
      method: fisher_dagger6
      n_agents: 3,4
      seed: 0
