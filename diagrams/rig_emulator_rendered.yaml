# The rig emulator seen through cameras: the emulated rig's tip measurements come
# from Drake-rendered 640x480 image pairs and the TipTracker (docs/camera.md),
# as a real rig's come from its camera node (python -m softarm_drake.camera serve).
# Run with: python -m softarm_drake.rig_emulator --scenario diagrams/rig_emulator_rendered.yaml
# and the controller side as for rig_emulator.yaml (simulate --scenario diagrams/rig.yaml).
name: rig_emulator_rendered
description: emulated rig for diagrams/rig.yaml, with the rendered camera
camera: !Rendered {}   # the built-in pair (diagrams/cameras/stereo_640x480)
rig:
  lockstep: true
  link_timeout_s: 1.0
