# Scenario 4 (dense, two obstacles), the paper's Table 2 scenario: along y = 36, three
# quarters of a clockwise turn of radius 18 about the upper obstacle, then north and out to
# about (-1, 73) (journal Fig. 5(d), read off to about +-1 m).
# Obstacle radius 7.2 m (an 8 m reading is kept as scenario `4r8`): the target
# passes through the gap between the discs, so no tracker can keep more clearance there than
# the target's own 18 - radius. With 8 m that is 10.0 m, yet the paper's FISHER keeps 10.41 +-
# 0.09 m and the journal's experts 10.8 m; 7.2 m (within the +-1 m reading) gives the target
# 10.8 m, the journal experts' clearance.
name: "4"
description: dense, obstacles of radius 7.2 at (0, +-18); three-quarter turn about the upper one, out to (-1, 73)
obstacles:
  - {center: [0.0, 18.0], radius: 7.2}
  - {center: [0.0, -18.0], radius: 7.2}
target:
  start: [-41.0, 36.0]
  heading_deg: 0.0
  speed: 1.2
  path:
    - {kind: line, length: 41.0}
    - {kind: arc, radius: 18.0, angle_deg: -270.0}
    - {kind: line, length: 20.0}
    - {kind: arc, radius: 30.0, angle_deg: -33.0}
    - {kind: line, length: 22.24}
start:
  heading_deg: 0.0
