# The paper's obstacle scene [XU22 §4.3.1]: one cuboid with vertices
# (35..140, 40..140, 650..780) mm, start (0, 130, 710) mm, goal (130, 0, 730) mm.
# Frame A, metres. The 30 mm alert margin exceeds half the actuator width (25 mm).
name: paper_scene
description: XU22 obstacle avoidance scene, one cuboid between start and goal.
start: [0.0, 0.130, 0.710]
goal: [0.130, 0.0, 0.730]
alert_margin: 0.030
obstacles:
  - {name: box1, min: [0.035, 0.040, 0.650], max: [0.140, 0.140, 0.780]}
