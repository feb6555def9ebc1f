# A lying capsule (a rounded bar) across the way from start to goal; its
# band is a capsule of radius 0.025 + 0.03 m. The analytic kernel covers it.
name: shapes_capsule
description: One capsule (r 25 mm, 120 mm long), tilted 20 degrees, across the paper's start-goal line.
start: [0.0, 0.130, 0.710]
goal: [0.130, 0.0, 0.730]
alert_margin: 0.030
obstacles:
  - name: bar
    capsule: {radius: 0.025, length: 0.120}
    X_AO: {translation: [0.085, 0.085, 0.720], rotation: !Rpy {deg: [70, 0, -45]}}
