# @package _global_
# method=dagger (ours, the reference for what expert queries buy): BC's actor and loss on the states
# the learner itself reaches, each labelled online by the sim2sim expert (stage=dagger); 2000
# demonstration-only updates first, then 0.25 updates per frame on the demonstrations and the
# labelled steps. Validated every 8 episodes, kept at its best, stopped after 6 evaluations without a
# gain of 0.02 (from episode 64 on), 200 episodes at most. Every label is an expert query: the
# budget's `expert_labels`. Evaluated like MASAC (experiments/evaluate_sweep.py).
defaults:
  - override /stage: dagger

dagger:
  algo:
    bc_pretrain_updates: 2000
  experiment:
    episodes: 200
    warmup_steps: 0
    utd: 0.25
    eval_interval: 8
    patience: 6
    min_delta: 0.02
    patience_after: 64
    checkpoint_interval: 8
    progress: false
    num_threads: 1
