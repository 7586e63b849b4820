# waypoint.*: SAC for the sim2sim expert's point-reaching policy; the AUV dynamics come from the root
# `env` and `dynamics` groups, `seed` seeds it. `waypoint.ship=true` also writes
# src/fisher_rl/experts/weights/waypoint.pt (the shipped policy). Schema: WaypointStageConfig.
defaults:
  - schema
  - _self_
