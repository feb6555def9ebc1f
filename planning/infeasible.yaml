# No feasible path, although start and goal are valid. The start (arm hanging
# straight) sits inside a square tube of four thin walls around the z axis
# (free half-width 15 mm after the 30 mm alert expansion), from z = 0.59 m
# down past the planning box. A tip inside the tube cannot climb out over its
# top: the tube's alert region starts at z = 0.56 m, while near the axis the
# highest reachable tip is the rest pose, z = 0.574 m. The goal outside is
# valid: its PEA2 axis clears the tube's alert region.
name: infeasible
description: The start is trapped in a tube the tip cannot leave.
start: [0.0, 0.0, 0.700]
goal: [0.140, 0.000, 0.680]
alert_margin: 0.030
obstacles:
  - {name: wall_px, min: [0.045, -0.049, 0.590], max: [0.049, 0.049, 1.100]}
  - {name: wall_mx, min: [-0.049, -0.049, 0.590], max: [-0.045, 0.049, 1.100]}
  - {name: wall_py, min: [-0.045, 0.045, 0.590], max: [0.045, 0.049, 1.100]}
  - {name: wall_my, min: [-0.045, -0.049, 0.590], max: [0.045, -0.045, 1.100]}
