# The rig emulator (python -m softarm_drake.rig_emulator): the simulated
# valves, plant and camera of the paper's control test behind the rig's LCM
# channels. Valves, camera, controller timing and limits, task start and log
# period must match the controller's scenario (diagrams/rig.yaml): both take
# the defaults here. The arm may differ: it stands for the real arm, which the
# controller's model only approximates (docs/model_fit.md fits one to the
# other). See softarm_drake/rig/config.py for the rig section.
name: rig_emulator
description: emulated rig for diagrams/rig.yaml
rig:
  lockstep: true
  link_timeout_s: 1.0
