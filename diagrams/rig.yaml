# The paper's control test against the rig over LCM (docs/rig.md): the same
# controller diagram, the hardware-interface station instead of the
# simulated one. Start the rig first (or the emulator:
#   python -m softarm_drake.rig_emulator &
# ), then: python -m softarm_drake.simulate --scenario diagrams/rig.yaml
name: rig_control_test
description: paper control test through the LCM hardware interface
station: rig
task:
  trials: 30
rig:
  lockstep: true        # false for a real rig (both sides in real time)
  link_timeout_s: 1.0   # watchdog: no tip measurement for this long -> vent
