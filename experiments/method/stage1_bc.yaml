# @package _global_
# method=stage1_bc (ours): stage1_paper anchored by behaviour cloning (docs/madac.md): 2000 actor-only
# BC steps on the demonstrations before the first collection, then 0.4 x max(1, mean |Q|) x the BC
# NLL in SAC's actor loss (TD3+BC's balance).
defaults:
  - stage1_paper
  - _self_

madac:
  algo:
    bc_pretrain_updates: 2000
    bc_weight: 0.4
