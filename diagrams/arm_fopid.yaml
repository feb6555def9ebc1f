# The paper's control test (home -> (0.100, 0.110, 0.670) m) with the arm's
# fopid controller instead of PID + ILC (docs/identification.md on the arm). No learning:
# the trials repeat; compare with paper_control_test.yaml (PID + ILC) in
#   python -m softarm_drake.compare_controllers --plant arm
name: arm_fopid
description: control test, fopid controller
task:
  trials: 2
# tuned by ITAE on the station's linearised per-axis model
# (python -m softarm_drake.compare_controllers --plant arm --tune prints them)
control_law: !Fopid
  axes:
    - {kp: 134586.0, ki: 173547.0, kd: 40080.0, lam: 0.9876, mu: 0.5261}
    - {kp: 180278.0, ki: 183783.0, kd: 59.0, lam: 1.0, mu: 0.5017}
    - {kp: 70494.0, ki: 47866.0, kd: 6128.0, lam: 0.9976, mu: 0.5160}
  oustaloup: {omega_low_rad_s: 0.001, omega_high_rad_s: 10.0, order: 5}
