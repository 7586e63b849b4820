# @package _global_
# method=fisher_dagger: method=fisher, then MAIGDT refined on the expert's take-overs from its own
# rollouts in 2 DAgger rounds (session 10, our addition; docs/maigdt.md, docs/results.md Table 2).
# In each round the trained MAIGDT drives 150 of every 200 steps of 30 expert rollouts and the
# expert takes over in between; every step is labelled with the expert's action (clean), and
# MAIGDT continues for 1000 more updates on its data plus all the rounds' take-overs. It halves
# Table 2's mean danger time on 3 seeds (session 10, in the radius-8 geometry now called scenario
# 4r8), but adds ~16 min to each FISHER job, which takes the 12-job Table 2 sweep past 2 hours on
# 2 cores; so `method=fisher` stays without it.
#   python -m fisher_rl -cd experiments -cn table2 -m method=fisher_dagger seed=0,1,2
defaults:
  - fisher
  - _self_

stage:
  takeover:
    episodes: 30
    noise_levels: [0.0]
    noise_burst: 150
    noise_period: 200
    action_label: clean
  refine_updates: 1000
  refine_rounds: 2
