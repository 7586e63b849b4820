# @package _global_
# method=madac_bc: MADAC with the behaviour-cloning warm start that FISHER's Table 2 runs use
# (docs/madac.md): 2000 actor-only BC steps on the expert pairs, then a BC term x mean|Q| in SAC's
# actor loss. Same budget as method=madac. Not the paper's MADAC: Fig. 3 shows it beside it.
defaults:
  - madac
  - _self_

madac:
  algo:
    bc_pretrain_updates: 2000
    bc_weight: 0.4
