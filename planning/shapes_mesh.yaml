# A part from CAD: an L-shaped bracket (models/bracket.obj, millimetres,
# scaled to metres). Obstacles from meshes are their convex hulls, as in
# Drake's proximity queries. Needs the Drake checker.
name: shapes_mesh
description: An L-shaped bracket mesh (its convex hull) between the paper's start and goal.
start: [0.0, 0.130, 0.710]
goal: [0.130, 0.0, 0.730]
alert_margin: 0.030
obstacles:
  - name: bracket
    mesh: {file: models/bracket.obj, scale: 0.001}
    X_AO: {translation: [0.075, 0.075, 0.700], rotation: !Rpy {deg: [0, 0, 45]}}
