# The built-in camera pair of camera: !Rendered (docs/camera.md):
# 640x480, 46 deg horizontal field of view, 0.83 m from the workspace centre,
# 90 deg apart, looking slightly up at the tip so that the arm never hides the ball.
image_width: 640
image_height: 480
camera_name: cam_x
camera_matrix:
  rows: 3
  cols: 3
  data: [770.0, 0.0, 319.5, 0.0, 770.0, 239.5, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.0, 0.0, 0.0, 0.0, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [770.0, 0.0, 319.5, 0.0, 0.0, 770.0, 239.5, 0.0, 0.0, 0.0, 1.0, 0.0]
X_AC:
  translation: [0.85, 0.05, 0.85]
  rpy_deg: [104.7083, 0.0, -90.0]
