# @package _global_
# method=stage1_bc_absorbing (ours): BC anchoring (stage1_bc) and the absorbing fix
# (stage1_absorbing) together. Under BC anchoring the policy rarely terminates, so DAC's uniform
# weighting leaves the absorbing state nearly unseen by D; the occupancy weight and a flag of 10
# give it its discounted share of D's and the critic's batches.
defaults:
  - stage1_paper
  - _self_

madac:
  algo:
    bc_pretrain_updates: 2000
    bc_weight: 0.4
    absorbing: occupancy
    absorbing_scale: 10.0
