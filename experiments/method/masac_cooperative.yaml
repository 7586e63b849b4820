# @package _global_
# method=masac_cooperative: MASAC trained on the cooperative reward (eq. 15); evaluated as column masac_cooperative.
defaults:
  - masac
  - _self_

reward: cooperative
