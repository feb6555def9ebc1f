# A crate turned 45 degrees about z and tipped 15 degrees: a posed box, whose
# alert region is the rounded box (signed distance below the margin), not an
# expanded box. Needs the Drake checker.
name: shapes_tilted_box
description: One box (40 x 120 x 100 mm) turned -45 deg about z and tipped 15 deg, across the start-goal line.
start: [0.0, 0.130, 0.710]
goal: [0.130, 0.0, 0.730]
alert_margin: 0.030
obstacles:
  - name: crate
    box: {size: [0.040, 0.120, 0.100]}
    X_AO: {translation: [0.080, 0.080, 0.720], rotation: !Rpy {deg: [15, 0, -45]}}
