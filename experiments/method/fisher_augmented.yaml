# @package _global_
# method=fisher_augmented: FISHER end to end (stage=pipeline: experts -> MADAC -> offline dataset -> MAIGDT
# -> evaluation of experts, MADAC and MAIGDT -> report), with the experiments' budgets: MADAC as
# method=madac with the BC warm start, the dataset with AR(1) action noise, MAIGDT as
# method=maigdt_noact with one set of weights per AUV, trained on the dataset, the expert
# demonstrations and 30 rollouts of the expert perturbed in bursts (our additions). The step artefacts
# (checkpoints, metrics.json, evaluation.json) stay inside the job's directory, so that
# `stage=report path=<multirun dir>` finds the evaluations. Re-running a sweep into the same
# hydra.sweep.dir reuses completed steps and continues a killed one from its checkpoint.
defaults:
  - override /stage: pipeline

pipeline:
  work_dir: ${hydra:runtime.output_dir}/pipeline
  maigdt_with_experts: true  # the seed-0 stage-1 policy itself hits an obstacle; the experts keep 10 m
  # 30 rollouts of the expert perturbed in bursts, AR(1) noise 0.5 / 0.7 / 1.0 in 25 of every 100
  # steps; MAIGDT skips the perturbed steps and learns the expert's recoveries in between, from
  # executed actions that the following states agree with (docs/maigdt.md, docs/history.md).
  # DART instead (the noise-free actions in the states of rollouts noisy at every step) was barely
  # fit: Φ's z, read from those noisy states, contradicted the labels.
  expert_dart:
    episodes: 30
    noise_levels: [0.5, 0.7, 1.0]
    noise_burst: 25
    noise_period: 100
    action_label: executed
madac:
  algo:
    # behaviour cloning from the 10 expert episodes (docs/madac.md): 2000 actor-only steps, then
    # a BC term x mean|Q| in SAC's actor loss. Without it MADAC reached 0.15-0.49 on scenario 4
    # in these 50,000 frames; with it 1.00 at episode 10.
    bc_pretrain_updates: 2000
    bc_weight: 0.4
  experiment:
    episodes: 1000         # the budget is total_frames, as MASAC's (see table2.yaml)
    total_frames: 50000
    utd: 0.25
    warmup_steps: 1000
    eval_interval: 10
    checkpoint_interval: 10   # a policy snapshot every 10 episodes: the dataset rolls out 3 of them
    progress: false
    num_threads: 1         # the sweeps run 2 jobs at a time on 2 cores (make run's pipeline uses 2)
# The dataset and MAIGDT settings of the Fig. 5 / Fig. 6 runs on MADAC + BC data (docs/maigdt.md):
# white noise up to 1.0 x half range (the stage default) drowned the yaw command; AR(1) noise at
# lower levels keeps the sub-optimal episodes informative.
dataset:
  rollout:
    episodes: 40
    noise_levels: [0.0, 0.1, 0.2, 0.4]
    noise_correlation: 0.9
maigdt:
  algo:
    action_dropout: 1.0    # no action tokens: against the copycat shortcut a_t ~ a_{t-1}
    obs_norm: dataset
    share_params: false    # one GDT per AUV: the two AUVs play different roles around the obstacle
    warmup_steps: 200
  experiment:
    updates: 3000
    eval_interval: 500
    checkpoint_interval: 500
    num_threads: 1
    progress: false
