# stage=evaluate stage.policy=<checkpoint.pt | experts>: E deterministic episodes (one batch);
# writes evaluation.csv / evaluation.json / evaluation.mcap (+ trajectory.png) in the run dir.
defaults:
  - evaluate_schema
  - _self_

name: evaluate
policy: experts
episodes: 10
plot: true
