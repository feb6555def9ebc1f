# Control test on an arm with rate-independent hysteresis (Bouc-Wen, n = 1):
# a loop of +-600 Pa-equivalent on every mode. The learning, repeated from the
# same home state, compensates it like any repeatable disturbance.
name: hysteresis
arm:
  hysteresis_pressure_pa: 600.0
task:
  trials: 15
