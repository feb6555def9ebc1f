# paper_obstacle_tracking.yaml seen through three rendered cameras (docs/camera.md): the
# paper's obstacle hides the tip from cam_x at the start, so the trio's third camera
# (cameras/trio_640x480, relative to this file) and min_views: 2 keep the tip tracked
# whenever two cameras see it; the tracker prefers views where the ball is whole.
# Otherwise as paper_obstacle_tracking.yaml.
name: paper_obstacle_tracking_rendered
camera: !Rendered
  calibration_dir: cameras/trio_640x480
  tracker:
    min_views: 2
    max_reprojection_error_px: 1.0
tracking:
  scene: paper_scene   # a built-in scene (planning/paper_scene.yaml) or a file path
  planner: astar
  spacing_m: 0.01
  waypoint_spacing_m: 0.005
  reach_tolerance_m: 0.003
  goal_tolerance_m: 0.002
  hold_time_s: 2.0
  repulsion: true
  repulsion_gain: 2.0
  max_duration_s: 180.0
  timing: !Timed       # the target moves along the path (docs/tracking.md)
    speed_m_s: 0.012
    accel_m_s2: 0.0025
    lead_s: 1.0
  goal_trim_gain_per_s: 1.0
controller:
  kp: [800.0, 800.0, 150.0]   # z: half the waypoint tuning's, else the tip overshoots steep final legs
  kd: [600.0, 600.0, 250.0]
  feedforward: static_map
  antagonistic_bias_pa: 4500.0
  ilc:
    law: none
