# The paper's control test (home -> (0.100, 0.110, 0.670) m) with the arm's
# mpc controller instead of PID + ILC (docs/identification.md on the arm). No learning:
# the trials repeat; compare with paper_control_test.yaml (PID + ILC) in
#   python -m softarm_drake.compare_controllers --plant arm
name: arm_mpc
description: control test, mpc controller
task:
  trials: 2
control_law: !Mpc {}
