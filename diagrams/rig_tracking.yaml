# Plan and track around obstacles against the rig over LCM (docs/tracking.md,
# "On the rig"): the paper's obstacle-avoidance run (paper_obstacle_tracking.yaml,
# layered under this file by `base:`) through the hardware-interface station.
# Start the rig first, holding the same scene (or the emulator:
#   python -m softarm_drake.rig_emulator --scene paper_scene &
# ), then: python -m softarm_drake.simulate --scenario rig_tracking [--scene NAME]
# Before planning, the controller listens rig.scene_wait_s for the scene the rig
# declares: other obstacles than the plan's are refused (exit 2); displaced ones
# are reported and the geofence guards them too.
base: paper_obstacle_tracking
name: rig_tracking
description: plan-and-track through the LCM hardware interface
station: rig
rig:
  lockstep: true        # false for a real rig (both sides in real time)
  link_timeout_s: 1.0
