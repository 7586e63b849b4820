# @package _global_
# method=fisher_dac_kept (ours): method=fisher_dac with the offline dataset drawn from the kept
# stage-1 policy alone (40 rollouts, no training snapshots), where the paper's dataset mixes the kept
# policy with 3 training snapshots, the first from early training.
#   python -m fisher_rl -cd experiments -cn table2 method=fisher_dac_kept seed=0 \
#       pipeline.stage1_from=<the stage1_dac job directory of seed 0> "pipeline.methods=[maigdt,maigdt_safe]"
defaults:
  - fisher_dac
  - _self_

pipeline:
  label: fisher_dac_kept
dataset:
  rollout:
    snapshots: 0
