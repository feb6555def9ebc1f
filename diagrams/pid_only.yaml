# The control test with PID only (no learning): every trial looks like trial 1.
name: pid_only
task:
  trials: 3
controller:
  ilc:
    law: none
