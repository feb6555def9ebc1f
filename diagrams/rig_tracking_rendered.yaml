# rig_tracking.yaml seen through the three rendered cameras of
# paper_obstacle_tracking_rendered.yaml, for the emulator: run it with
#   python -m softarm_drake.rig_emulator --scenario rig_tracking_rendered &
#   python -m softarm_drake.simulate --scenario rig_tracking_rendered
# The emulator's SceneGraph holds the scene, so the paper's box hides the ball from
# cam_x at the start; its emulator.json counts each camera's views without the ball.
# The controller side renders nothing: its camera section only has to keep the timing.
base: rig_tracking
name: rig_tracking_rendered
description: plan-and-track over LCM, the emulator seeing through three rendered cameras
camera: !Rendered
  calibration_dir: cameras/trio_640x480
  tracker:
    min_views: 2
    max_reprojection_error_px: 1.0
