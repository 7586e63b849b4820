# @package _global_
# stage=madac: FISHER stage 1 (MADAC; the root `discriminator=decentralized` gives MAIDAC).
# Its settings: madac.* (conf/madac/default.yaml), and expert.* for the demonstrations it imitates.
defaults:
  - /expert: default
  - /madac: default
  - _self_

stage: madac
