# The control test with the paper's learning law taken literally [XU22 eq. 1, 3, 4]:
# P_comp = PID + min(P^{t-1}_{out,k}, P_set), accumulated into P_out every step.
# After trial 1 the clamp is active at every step, so the "learning" is a
# constant ramp of P_set per step: the rise is faster, and with the paper's
# incremental PID (K_I = 0 here: any K_I > 0 is a double integrator that makes
# the loop oscillate) it leaves a steady offset P_set / K_P and stops learning.
name: paper_control_test_paper_law
task:
  trials: 30
controller:
  ilc:
    supervisor:
      enabled: false   # the paper's law as written: nothing checks it
    law: paper
    paper_set_pa: [20.0, 20.0, 20.0]
