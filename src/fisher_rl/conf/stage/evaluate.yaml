# @package _global_
# stage=evaluate evaluate.policy=<checkpoint.pt | policy.pt | experts | pursuit> evaluate.suite=<suite>:
# the suite's episodes, published with evaluate.registry=results/<experiment> (docs/evaluation.md).
defaults:
  - /expert: default
  - /evaluate: default
  - _self_

stage: evaluate
