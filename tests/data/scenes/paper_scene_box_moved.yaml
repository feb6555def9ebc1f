# The paper's scene (planning/paper_scene.yaml) with its box moved 25 mm toward
# the planned path's second leg (-y; the leg runs along x at y = 0..10 mm): the
# bench's obstacle is not where the plan has it. Tracked unguarded, the arm's
# body cuts into it; the geofence must vent first (tests/test_rig_tracking.py).
name: paper_scene
description: paper_scene with box1 moved (0, -25, 0) mm
start: [0.0, 0.130, 0.710]
goal: [0.130, 0.0, 0.730]
alert_margin: 0.030
obstacles:
  - {name: box1, min: [0.035, 0.015, 0.650], max: [0.140, 0.115, 0.780]}
