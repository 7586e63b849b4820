# @package _global_
# method=stage1_paper: FISHER's stage 1 as the paper describes it (method=fisher's MADAC step: spectral
# norm, gradient penalty 1, D at SAC's lr 3e-4, DAC's uniform replay of absorbing rows, no BC), run
# alone (stage=madac) with MASAC's frame floor: patience counts from 190,000 env frames on, so that
# every stage-1 candidate of experiments/stage1_recipe.yaml trains at least as long as the MASAC
# baseline does. The reference the other stage1_* candidates change one thing of.
defaults:
  - override /stage: madac

discriminator: centralized
madac:
  algo:
    use_spectral_norm: true
    gp_weight: 1.0
    alpha_init: 0.1
    bc_pretrain_updates: 0
    bc_weight: 0.0
    absorbing: uniform
    absorbing_scale: 1.0
  experiment:
    episodes: 100000
    total_frames: 600000     # a cap only: patience ends the run
    utd: 0.25
    warmup_steps: 1000
    eval_interval: 8         # episodes: one batch of 8 full-length episodes at 8 envs
    patience: 6
    min_delta: 0.02
    patience_after: 64
    patience_after_frames: 190000   # MASAC's floor (method=masac)
    checkpoint_interval: 8
    progress: false
    num_threads: 1
  dataset:
    episodes: 0
    publish: false
