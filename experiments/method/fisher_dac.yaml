# @package _global_
# method=fisher_dac (ours): FISHER's stage 2 exactly as method=fisher's (the offline dataset of 40
# rollouts of the kept policy and 3 training snapshots; MAIGDT on it alone), built on a finished
# stage-1 run of method=stage1_dac (the paper's MADAC with DAC's discriminator defaults, chosen on
# validation by experiments/stage1_recipe.yaml) instead of on the paper's MADAC:
#   python -m fisher_rl -cd experiments -cn table2 method=fisher_dac seed=0 \
#       pipeline.stage1_from=<the stage1_dac job directory of seed 0>
# The stage-1 run is evaluated and published on its own (experiments/evaluate_sweep.py --label
# stage1_dac); this job publishes fisher_dac and fisher_dac_safe.
defaults:
  - fisher
  - _self_

pipeline:
  label: fisher_dac
  stage1_label: stage1_dac
  stage1_from: ???
  methods: [maigdt, maigdt_safe]
