# dataset.*: the offline dataset's settings, alone (stage=dataset dataset.checkpoint=<checkpoint.pt>)
# and as the pipeline's dataset step (which sets the checkpoint itself). Schema and defaults:
# fisher_rl.stages.dataset.DatasetStageConfig; the rollouts' own under dataset.rollout
# (OfflineDatasetConfig: episodes, snapshots, noise levels x half the action range, AR(1) noise).
defaults:
  - schema
  - _self_
