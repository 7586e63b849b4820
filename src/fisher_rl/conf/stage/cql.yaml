# @package _global_
# stage=cql: the CQL offline baseline of FISHER stage 2 (Kumar et al. 2020, TorchRL CQLLoss).
# Its settings: cql.* (conf/cql/default.yaml), and expert.* for the tasks' expert files.
defaults:
  - /expert: default
  - /cql: default
  - _self_

stage: cql
