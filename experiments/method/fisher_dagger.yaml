# @package _global_
# method=fisher_dagger: method=fisher_augmented, then MAIGDT refined on the expert's take-overs from
# its own rollouts in 2 DAgger rounds (our addition; docs/maigdt.md, docs/history.md).
# In each round the trained MAIGDT drives 150 of every 200 steps of 30 expert rollouts and the
# expert takes over in between; every step is labelled with the expert's action (clean), and
# MAIGDT continues for 1000 more updates on its data plus all the rounds' take-overs. It halves
# Table 2's mean danger time on 3 seeds (in scenario 4r8, the radius-8 geometry) and keeps it at 0
# in all 3 seeds on the version-2 expert, where fisher_augmented alone fails one. It adds the two
# refinement rounds (~10-16 min) to each FISHER job.
#   python -m fisher_rl -cd experiments -cn table2 -m method=fisher_augmented seed=0,1,2   # without it
defaults:
  - fisher_augmented
  - _self_

pipeline:
  takeover:
    episodes: 30
    noise_levels: [0.0]
    noise_burst: 150
    noise_period: 200
    action_label: clean
  refine_updates: 1000
  refine_rounds: 2
