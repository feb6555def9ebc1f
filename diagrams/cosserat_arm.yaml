# The paper's control test on an arm whose physics was written elsewhere: a
# Cosserat rod simulated by PyElastica (softarm_drake/arm/cosserat.py) with
# pressure-stiffened segments, chambers that fill faster than they exhaust,
# extra (higher) modes, and valves with a 3 kPa dead zone and a 20 ms response.
# The controller keeps designing on its own model (arm, valves: the defaults),
# as it would on a real arm (docs/control.md, "Arms the controller was not
# designed on"). Over LCM: diagrams/rig_emulator_cosserat.yaml.
name: cosserat_arm
description: control test on a PyElastica Cosserat-rod arm (not the design model)
task:
  trials: 30
plant: !CosseratPlant
  valves:
    dead_zone_pa: 3000.0
    time_constant_s: 0.02
