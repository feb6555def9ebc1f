# The paper's control test [XU22 §3.3] seen through cameras: Drake renders a
# 640x480 colour image pair of the arm and its yellow tip ball every frame, and
# the TipTracker finds and triangulates the ball (docs/camera.md). Same task,
# controller and timing as paper_control_test.yaml.
name: paper_control_test_rendered
description: >
  XU22 control test with the rendered camera: the measured tip comes from pixels
  (the built-in camera pair, diagrams/cameras/stereo_640x480), not from the
  simulator's true tip plus noise.
task:
  start_m: [0.0, 0.0, 0.604]
  target_m: [0.100, 0.110, 0.670]
  trials: 30
  trial_duration_s: 30.0
controller:
  period_s: 0.2
  offset_s: 0.05
  kp: [4500.0, 4500.0, 1500.0]
  ki: [0.0, 0.0, 0.0]
  kd: [600.0, 600.0, 250.0]
  pressure_limit_pa: [25000.0, 25000.0, 25000.0, 25000.0, 25000.0]
  ilc:
    law: norm_optimal
camera: !Rendered {}   # the built-in pair (diagrams/cameras/stereo_640x480)
simulation:
  time_step_s: 0.025
  seed: 0
