# @package _global_
# method=madac: FISHER stage 1, MADAC (centralised discriminator), with the experiments' stage-1
# budget (2 CPU cores: ~100 episodes at 0.25 updates per frame, ~20-25 min per run on scenario 1
# on one core). Every key can be overridden on the command line, e.g. madac.experiment.episodes=200.
defaults:
  - override /stage: madac

discriminator: centralized
madac:
  experiment:
    episodes: 100
    utd: 0.25
    warmup_steps: 1000
    eval_interval: 10        # episodes between deterministic evaluations (the curves' points)
    checkpoint_interval: 25
    progress: false          # parallel jobs: no interleaved tqdm bars (rows are in madac/scalars/)
  dataset:                   # stage 2's dataset comes from `stage=dataset` on one chosen checkpoint:
    episodes: 0              # no per-job dataset (madac.dataset.episodes=40 writes offline_dataset.mcap)
    publish: false           # and never the shared <paths.data>/madac_scenario<id>_n<N>.mcap
