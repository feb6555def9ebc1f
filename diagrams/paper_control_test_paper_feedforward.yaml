# Our reading of the paper's prose: the clamped previous output enters as a
# feedforward on P_out (u^t = min(u^{t-1}, P_set) + feedback^t), i.e. P-type
# ILC on the feedback output. With P_set at the pressure limit the memory
# grows trial after trial, as the paper warns ("increase indefinitely"): a
# textbook case of transient growth in ILC.
name: paper_control_test_paper_feedforward
task:
  trials: 30
controller:
  ilc:
    supervisor:
      enabled: false   # the paper's law as written: nothing checks it
    law: paper_feedforward
    paper_set_pa: [25000.0, 25000.0, 25000.0]
