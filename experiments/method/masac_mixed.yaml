# @package _global_
# method=masac_mixed: MASAC trained on the mixed reward (eq. 15); evaluated as column masac_mixed.
defaults:
  - masac
  - _self_

reward: mixed
