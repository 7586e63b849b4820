# @package _global_
# method=maigdt_noact: MAIGDT without action tokens (action_dropout 1.0: the model reads (z, s)
# only, against the copycat shortcut a_t ~ a_{t-1}) and with standardised observations
# (obs_norm=dataset), 3000 updates: the setting of the Fig. 5 and Fig. 6 runs on the MADAC + BC
# datasets with AR(1) action noise (docs/history.md, earlier measurements). Not the stage default.
defaults:
  - maigdt
  - _self_

maigdt:
  algo:
    action_dropout: 1.0
    obs_norm: dataset
  experiment:
    updates: 3000
