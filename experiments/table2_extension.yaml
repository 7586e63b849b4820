# Table 2, extension to larger swarms (journal): FISHER as the paper describes it (method=fisher)
# on scenario 4 with N = 3 and 4, 3 training seeds each, on the test suite; each N publishes to
# its own registry, results/table2_n<N>. MASAC runs from table2.yaml on the reward setting of N = 2
# with the best validation score (the "Selection on validation" table of results/table2's report,
# never its test columns): cooperative (docs/results.md). experiments/evaluate_sweep.py publishes
# it to the same registries:
#   python -m fisher_rl -cd experiments -cn table2_extension -m
#   python -m fisher_rl -cd experiments -cn table2 -m method=masac_cooperative n_agents=3 seed=0,1,2 \
#       hydra.sweep.dir=multirun/table2_extension/masac_cooperative_n3                # and N = 4 into _n4
#   python experiments/evaluate_sweep.py multirun/table2_extension/masac_cooperative_n3 --registry results/table2_n3
#   python -m fisher_rl stage=report path=results/table2_n3
defaults:
  - table2
  - _self_

pipeline:
  registry: results/table2_n${n_agents}

hydra:
  sweep:
    dir: multirun/table2_extension/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    params:
      method: fisher
      n_agents: 3,4
      seed: 0,1,2
