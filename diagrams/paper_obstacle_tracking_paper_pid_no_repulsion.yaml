# The paper's tracking controller for comparison: its PID alone (control-test
# gains, P_out,0 = 0, quadrant rule, no feedforward, no antagonistic bias),
# repulsion OFF. It starts by venting the start pose's pressures and
# cannot hold the bends near the axes (valve dead zone): docs/tracking.md.
name: paper_obstacle_tracking_paper_pid_no_repulsion
tracking:
  scene: paper_scene   # a built-in scene (planning/paper_scene.yaml) or a file path
  # this file shows the paper's PID leaving the path (tens of mm): the geofence would
  # rightly vent at its corridor (docs/tracking.md), so it is off here, in simulation only
  geofence: {enabled: false}
  planner: astar
  spacing_m: 0.01
  waypoint_spacing_m: 0.005
  reach_tolerance_m: 0.003
  goal_tolerance_m: 0.002
  hold_time_s: 2.0
  repulsion: false
  repulsion_gain: 2.0
  max_duration_s: 180.0
  timing: !Waypoints {}   # as the paper: one waypoint at a time
  goal_trim_gain_per_s: 0.0
controller:
  kp: [4500.0, 4500.0, 1500.0]
  kd: [600.0, 600.0, 250.0]
  feedforward: none
  antagonistic_bias_pa: 0.0
  ilc:
    law: none
