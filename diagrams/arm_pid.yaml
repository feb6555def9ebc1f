# The paper's control test (home -> (0.100, 0.110, 0.670) m) with the arm's
# pid controller instead of PID + ILC (docs/identification.md on the arm). No learning:
# the trials repeat; compare with paper_control_test.yaml (PID + ILC) in
#   python -m softarm_drake.compare_controllers --plant arm
name: arm_pid
description: control test, pid controller
task:
  trials: 2
# tuned by ITAE on the station's linearised per-axis model
# (python -m softarm_drake.compare_controllers --plant arm --tune prints them)
control_law: !Pid
  kp: [197728.0, 179628.0, 62351.0]
  ki: [194833.0, 182133.0, 41141.0]
  kd: [4604.2, 1359.0, 1998.1]
  n_filter: 5.0
