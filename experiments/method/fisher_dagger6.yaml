# @package _global_
# method=fisher_dagger6: method=fisher_dagger with 6 DAgger rounds instead of 2 (our addition, for
# the larger swarms of experiments/table2_extension.yaml). At N = 4 (scenario 4, expert version 4,
# seed 0) the rear AUV of the column crossed the gap 3-4 m off the centre line after 2 rounds (5.36 s of danger
# time), 3.20 s after 4 and 0.00 s (8.10 m) after 6; N = 3 is at 0 s after every round. Each round
# adds 30 take-over rollouts and 1000 MAIGDT updates (~6-8 min at N = 4).
defaults:
  - fisher_dagger
  - _self_

pipeline:
  refine_rounds: 6
