# @package _global_
# stage=masac reward=cooperative|mixed|split: multi-agent SAC on the env reward (CTDE baseline).
# Its settings: masac.* (conf/masac/default.yaml), and expert.* for the normalisation constants.
defaults:
  - /expert: default
  - /masac: default
  - _self_

stage: masac
