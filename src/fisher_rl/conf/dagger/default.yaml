# dagger.*: DAgger, behaviour cloning on the learner's own states labelled online by the sim2sim
# expert. Schema and defaults: fisher_rl.stages.learners.DAggerStageConfig (the algorithm's under algo:
# fisher_rl.algos.dagger.DAggerConfig; the run's under experiment), e.g.
#   python -m fisher_rl stage=dagger scenario=4 dagger.experiment.episodes=200
defaults:
  - schema
  - _self_
