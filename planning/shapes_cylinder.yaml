# A vertical post (cylinder along A's z) between start and goal; its alert
# band is a rounded cylinder. Needs the Drake checker (auto picks it).
name: shapes_cylinder
description: One post (cylinder r 20 mm, 300 mm long) on the paper's start-goal line.
start: [0.0, 0.130, 0.710]
goal: [0.130, 0.0, 0.730]
alert_margin: 0.030
obstacles:
  - {name: post, cylinder: {radius: 0.020, length: 0.300}, X_AO: {translation: [0.070, 0.070, 0.760]}}
