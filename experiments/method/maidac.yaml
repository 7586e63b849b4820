# @package _global_
# method=maidac: MADAC with one discriminator per AUV (decentralised), same budget as method=madac.
defaults:
  - madac
  - _self_

discriminator: decentralized
