# The same control test with the plant and valves as continuous-time systems
# integrated by Drake's error-controlled RK3 (time_step_s: 0) instead of the
# fixed-step RK4: a check of the discretisation (slower).
name: continuous_plant
simulation:
  time_step_s: 0.0
simulator_config:           # Drake's SimulatorConfig
  integration_scheme: runge_kutta3
  accuracy: 1.0e-4
task:
  trials: 3
