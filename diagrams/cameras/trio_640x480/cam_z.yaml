# The third camera of the built-in trio (docs/camera.md): from the -x/-y side, 0.9 m from the
# workspace centre, so that an obstacle hiding the tip from one camera leaves two that see it.
image_width: 640
image_height: 480
camera_name: cam_z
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
  translation: [-0.62, -0.52, 0.85]
  rpy_deg: [103.4268, -0.0, 130.3894]
