# A sphere between the paper's start and goal (frame A, metres). Its alert
# region is the distance band: every point nearer than alert_margin to the
# sphere (a sphere of radius 0.04 + 0.03 m). The analytic kernel covers it.
name: shapes_sphere
description: One sphere (r 40 mm) on the line from the paper's start to its goal.
start: [0.0, 0.130, 0.710]
goal: [0.130, 0.0, 0.730]
alert_margin: 0.030
obstacles:
  - {name: ball, sphere: {radius: 0.040}, X_AO: {translation: [0.075, 0.075, 0.720]}}
