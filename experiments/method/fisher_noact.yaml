# @package _global_
# method=fisher_noact: method=fisher with stage 2's MAIGDT reading (z, s) only, without action tokens
# (action_dropout 1.0, against the copycat shortcut a_t ~ a_{t-1}); its observations standardised by
# the dataset as method=fisher's. Ours, not the paper's. Stage 1, the dataset and the expert demonstrations are method=fisher's, so on a work dir
# seeded with a fisher job's madac-* and dataset-* steps only MAIGDT trains; its stage 1 is already
# in the registry as madac_seed<N>, so only the MAIGDT policy is evaluated and published.
defaults:
  - fisher
  - _self_

pipeline:
  label: fisher_noact
  methods: [maigdt]
maigdt:
  algo:
    action_dropout: 1.0
