# @package _global_
# method=stage1_suite (ours): stage1_paper trained under the suites' conditions: the training envs
# draw the validation suite's perturbations every episode (train_conditions=suite, from the training
# seed), and the demonstrations are drawn under them too (expert.conditions=suite: their own file).
defaults:
  - stage1_paper
  - _self_

train_conditions: suite
expert:
  conditions: suite
