# Tracking scene: a sphere, a post and a tilted box around the way from the
# paper's start to its goal (frame A, metres); distance-band alert regions.
name: sphere_post_tilted
description: A sphere, a vertical post and a tilted box between the paper's start and goal.
start: [0.0, 0.130, 0.710]
goal: [0.130, 0.0, 0.730]
alert_margin: 0.030
obstacles:
  - {name: ball, sphere: {radius: 0.030}, X_AO: {translation: [0.100, 0.100, 0.690]}}
  - {name: post, cylinder: {radius: 0.015, length: 0.300}, X_AO: {translation: [0.040, 0.040, 0.800]}}
  - name: crate
    box: {size: [0.040, 0.080, 0.060]}
    X_AO: {translation: [0.110, 0.020, 0.810], rotation: !Rpy {deg: [20, 0, -30]}}
