# A wall across the whole planning box (x = 40..60 mm) with a vertical slit at
# y = 0: after the 30 mm alert expansion the slit is 12 mm wide. Beyond the
# wall, PEA2's axis must thread the slit too, so the goal side is a thin
# wedge around y = 0: a narrow passage for the tip and for the arm.
name: narrow_passage
description: Full-height wall with a 12 mm (after expansion) slit.
start: [-0.080, 0.120, 0.700]
goal: [0.130, 0.000, 0.730]
alert_margin: 0.030
obstacles:
  - {name: wall_minus_y, min: [0.040, -0.250, 0.400], max: [0.060, -0.036, 1.000]}
  - {name: wall_plus_y, min: [0.040, 0.036, 0.400], max: [0.060, 0.250, 1.000]}
