# Two cuboids between start and goal: the tip (and PEA2's axis) must weave
# between them. Frame A, metres.
name: two_obstacles
description: Two staggered cuboids; the path passes between them.
start: [-0.120, 0.060, 0.700]
goal: [0.120, -0.060, 0.720]
alert_margin: 0.030
obstacles:
  - {name: left, min: [-0.070, -0.150, 0.640], max: [-0.040, 0.010, 0.800]}
  - {name: right, min: [0.040, -0.010, 0.640], max: [0.070, 0.150, 0.800]}
