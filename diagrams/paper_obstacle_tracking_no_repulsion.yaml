# Obstacle-avoiding trajectory tracking [XU22 §4.2-4.3, Fig. 11-12]: plan on
# the paper's scene (optimal A*, 10 mm grid, smoothed), resample the path to
# 5 mm waypoints and feed them one by one to the controller; the next one is
# taken when the measured tip is within 3 mm. Repulsion OFF (compare with
# paper_obstacle_tracking.yaml, where it pushes the target out of alert regions).
#
# Controller: the paper's PID, no learning (a path is tracked once), plus the
# inverse static map of the current waypoint as feedforward and an
# antagonistic bias of 4.5 kPa on both bellows of each axis: with the valves'
# 4 kPa dead zone a single bellows cannot hold bends of less than ~40 mm, and
# the paper's path turns its corner 5-10 mm from the axes. With the static
# map carrying the motion, the PID only removes residual model error: its
# integral-like K_P is a sixth of the control test's (which, on a moving
# target, winds up and overshoots corners by ~10 mm).
name: paper_obstacle_tracking_no_repulsion
tracking:
  scene: paper_scene   # a built-in scene (planning/paper_scene.yaml) or a file path
  planner: astar
  spacing_m: 0.01
  waypoint_spacing_m: 0.005
  reach_tolerance_m: 0.003
  goal_tolerance_m: 0.002
  hold_time_s: 2.0
  repulsion: false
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
