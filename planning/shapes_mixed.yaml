# A fixture from an SDFormat file (models/fixture.sdf: a post, a ball, a tilted
# plate and a mesh block, welded to the model's frame), placed by X_AO, plus
# one of the paper's axis-aligned boxes. Needs the Drake checker.
name: shapes_mixed
description: SDFormat fixture (cylinder, sphere, tilted box, convex mesh) and an axis-aligned box.
start: [0.0, 0.130, 0.710]
goal: [0.130, 0.0, 0.730]
alert_margin: 0.030
obstacles:
  - {name: fixture, model: {file: models/fixture.sdf}, X_AO: {translation: [0.0, 0.0, 0.0]}}
  - {name: shelf, min: [-0.150, -0.150, 0.900], max: [0.150, -0.090, 0.930]}
