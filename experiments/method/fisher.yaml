# @package _global_
# method=fisher: FISHER as the paper describes it (stage=pipeline), the headline column of Table 2.
#   1. sim2sim experts: 10 demonstrations (the shared expert file);
#   2. MADAC: centralised discriminator with gradient penalty and spectral norm, no behaviour
#      cloning, trained until its validation return stops improving (patience: 6 evaluations in a
#      row, 8 episodes apart, without a gain of 0.02, counted from episode 64 and frame 123,584 on; the frame cap
#      only bounds a run that never settles), the best policy on validation kept;
#   3. the offline dataset: 40 rollouts of that policy and of 3 training snapshots, each acting by
#      its own stochastic policy (no added noise);
#   4. MAIGDT on that dataset alone: (z, s, a) tokens, one GDT per AUV, until its validation return
#      stops improving (patience 4 at 500 updates);
#   5. the test suite: experts, MADAC (stage 1) and FISHER, published to results/table2.
# No expert data in stage 2, no expert queries, no BC. method=fisher_nosn is the same with spectral
# norm off (the project's MADAC default); method=fisher_augmented and fisher_dagger are our additions.
defaults:
  - override /stage: pipeline

pipeline:
  work_dir: ${hydra:runtime.output_dir}/pipeline
  registry: results/table2
  label: fisher
  stage1_label: madac
  maigdt_with_experts: false
# Every setting that differs from its stage's default is written here, also those that equal
# `make run`'s (conf/stage/pipeline.yaml), so that a change to make run's budgets leaves this recipe alone.
madac:
  algo:
    use_spectral_norm: true
    alpha_init: 0.1
    bc_pretrain_updates: 0
    bc_weight: 0.0
  experiment:
    episodes: 100000
    total_frames: 600000   # a cap only: patience ends the run
    utd: 0.25
    warmup_steps: 1000
    eval_interval: 8         # episodes: one batch of 8 full-length episodes at 8 envs
    patience: 6
    min_delta: 0.02
    patience_after: 64   # episodes: the early flat part of the curve is not a plateau
    # and 64 full-length episodes of scenario 4 (1,931 steps) in env frames: while a policy loses
    # the target early its episodes are short, and 64 of them can end within 55 k frames
    patience_after_frames: 123584
    checkpoint_interval: 8   # a policy snapshot every 8 episodes: the dataset rolls out 3 of them
    progress: false
    num_threads: 1           # the sweeps run 2 jobs at a time on 2 cores
dataset:
  rollout:
    episodes: 40
    snapshots: 3
    noise_levels: [0.0]
    noise_correlation: 0.0
    sample_policy: true      # the policy's own stochastic actions: noise-free means from one start repeat one episode
    publish: false
maigdt:
  algo:
    action_dropout: 0.0      # the paper's (z, s, a) tokens
    obs_norm: dataset        # each feature standardised by the dataset's mean and std (docs/maigdt.md)
    share_params: false      # one GDT per AUV, as the paper
    warmup_steps: 500
  experiment:
    updates: 8000            # a cap only: patience ends the run
    eval_interval: 500
    patience: 4
    min_delta: 0.02
    checkpoint_interval: 500
    num_threads: 1
    progress: false
