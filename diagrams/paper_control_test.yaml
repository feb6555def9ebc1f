# The paper's control test [XU22 §3.3, Fig. 7-8]: from home (0, 0, 0.604) m to
# (0.100, 0.110, 0.670) m, 30 repeated trials, PID + norm-optimal ILC.
# Every key not given here takes its documented default (see
# softarm_drake/config/scenario.py and the dataclasses it names).
name: paper_control_test
description: >
  XU22 control test. Trial 1 is PID alone; from trial 2 on the learning memory
  (norm-optimal ILC with the static-map prior) adds its feedforward.
task:
  start_m: [0.0, 0.0, 0.604]
  target_m: [0.100, 0.110, 0.670]
  trials: 30
  trial_duration_s: 30.0
controller:
  period_s: 0.2
  offset_s: 0.05
  kp: [4500.0, 4500.0, 1500.0]
  ki: [0.0, 0.0, 0.0]
  kd: [600.0, 600.0, 250.0]
  pressure_limit_pa: [25000.0, 25000.0, 25000.0, 25000.0, 25000.0]
  ilc:
    law: norm_optimal
simulation:
  time_step_s: 0.025
  seed: 0
