# Table 2, extension to larger swarms: FISHER (method=fisher_dagger, as table2.yaml) on scenario 4 with N = 3 and 4, seed 0
# (add seeds with `-m seed=0,1,2`; MASAC baselines with `method=fisher_dagger,masac_cooperative,...`).
# Session 15, expert version 4, seed 0, both N at once: 1 h 01 min; N = 3 danger time 0, N = 4 5.36 s
# (docs/results.md "Session 15").
#   python -m fisher_rl -cd experiments -cn table2_extension -m
#   python -m fisher_rl stage=report path=multirun/table2_extension/<time> stage.group=true   # one table per N
defaults:
  - table2
  - _self_

hydra:
  sweep:
    dir: multirun/table2_extension/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    params:
      method: fisher_dagger
      n_agents: 3,4
      seed: 0
