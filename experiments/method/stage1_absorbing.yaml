# @package _global_
# method=stage1_absorbing (ours): stage1_paper with the absorbing fix. The absorbing rows weigh in D's
# loss and the critic's batches as the absorbing state weighs in the policy's discounted occupancy
# (each stands for the 1 / (1 - gamma) = 100 steps an ended episode stays there), and the absorbing
# flag enters D as 10 instead of 1, so that a Lipschitz D can score that state apart from the data
# (docs/madac.md, "Absorbing states").
defaults:
  - stage1_paper
  - _self_

madac:
  algo:
    absorbing: occupancy
    absorbing_scale: 10.0
