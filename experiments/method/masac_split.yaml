# @package _global_
# method=masac_split: MASAC trained on the split reward (eq. 15); evaluated as column masac_split.
defaults:
  - masac
  - _self_

reward: split
