# @package _global_
# stage=pipeline (the default job): experts -> MADAC -> offline dataset -> MAIGDT -> evaluation ->
# report. Each step reads the settings of its own stage, spelled as when that stage runs alone
# (expert.*, madac.*, dataset.rollout.*, maigdt.*, evaluate.*); the pipeline's own are pipeline.*
# (conf/pipeline/default.yaml). Below: the budgets of `make run` (<= 15 min on 2 cores, scenario 1);
# the paper's are experiments/method/fisher.yaml.
defaults:
  - /expert: default
  - /madac: default
  - /dataset: default
  - /maigdt: default
  - /evaluate: default
  - /pipeline: default
  - _self_

stage: pipeline

madac:
  algo:
    alpha_init: 0.1
  experiment:
    episodes: 40
    utd: 0.25
    eval_interval: 5
    checkpoint_interval: 5
    warmup_steps: 1000
    num_threads: 2          # the steps run one at a time, so each may use both cores
dataset:
  rollout:
    episodes: 24
    noise_levels: [0.0, 0.1, 0.2, 0.4]
    noise_correlation: 0.9  # AR(1) action noise in time: white noise drowns the yaw command (docs/madac.md)
    publish: false
maigdt:
  algo:
    # no action tokens and standardised observations: the settings that beat the dataset on
    # scenarios 1, 2 and 4 (docs/maigdt.md; with action tokens the model copies its last action)
    action_dropout: 1.0
    obs_norm: dataset
    warmup_steps: 100
  experiment:
    updates: 800
    eval_interval: 200
    eval_episodes: null     # the validation suite's
    checkpoint_interval: 200
    num_threads: 2
