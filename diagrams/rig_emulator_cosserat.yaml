# The rig emulator with a Cosserat-rod arm (PyElastica) instead of the
# design model: the arm a lab has in front of it differs from the model the
# controller designs on. Start it, then run the controller's rig scenario:
#   python -m softarm_drake.rig_emulator --scenario rig_emulator_cosserat &
#   python -m softarm_drake.simulate --scenario rig --out out/rig_cosserat
# The plant section is the emulator's only; valves, camera, timing and limits
# of the controller side stay the defaults (docs/rig.md, docs/control.md).
name: rig_emulator_cosserat
description: emulated rig with a PyElastica Cosserat-rod arm
rig:
  lockstep: true
  link_timeout_s: 1.0
plant: !CosseratPlant
  valves:
    dead_zone_pa: 3000.0
    time_constant_s: 0.02
