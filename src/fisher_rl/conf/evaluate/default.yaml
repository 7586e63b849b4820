# evaluate.*: one policy on one suite's episodes (one batch, deterministic actions), alone
# (stage=evaluate) and as the pipeline's evaluation steps (which set the policy and label). Writes
# evaluation.csv / evaluation.json / evaluation.mcap (+ trajectory.png) in the run dir, and with
# evaluate.registry=results/<experiment> an entry of the results registry (docs/evaluation.md).
# Schema and defaults: fisher_rl.stages.evaluate.EvaluateStageConfig.
defaults:
  - schema
  - _self_
