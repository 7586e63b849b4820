# cql.*: the CQL baseline's settings, alone (stage=cql) or in a sweep. Schema and defaults:
# fisher_rl.stages.cql.CQLStageConfig: the algorithm's under algo (fisher_rl.algos.cql.CQLConfig, the
# paper's training defaults), the run's under experiment (updates, validation, checkpoints). Data: the
# union of the offline datasets of cql.tasks (default: the run's scenario), by default
# <paths.data>/madac_scenario<id>_n<N>.mcap (stage=dataset); e.g.
#   python -m fisher_rl stage=cql scenario=2 cql.tasks=[2,2ccw]
defaults:
  - schema
  - _self_
