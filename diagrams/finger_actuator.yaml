# The [MEE25] finger-like bending actuator on a solenoid-valve rig (docs/identification.md).
# Used by: python -m softarm_drake.sysid --generate
#          python -m softarm_drake.compare_controllers --plant finger
# Every field is documented in softarm_drake/finger/scenario.py and model.py.
plant:
  natural_frequency_rad_s: 15.0
  damping_ratio: 0.35
  supply_pressure_pa: 40000.0
  fill_time_constant_s: 0.06
  exhaust_time_constant_s: 0.08
  max_pressure_pa: 30000.0
pwm:
  pwm_period_s: 0.02
  tick_s: 0.001
  full_duty_error_pa: 8000.0
  dead_band_pa: 200.0
  sensor_noise_pa: 30.0
sensor:
  noise_m: 0.0003
identification:
  duration_s: 120.0
  sample_period_s: 0.01
  # around the 10 kPa operating point (the static map stiffens 2x over
  # 0-30 kPa, which caps any linear model's fit near 78 %; docs/identification.md)
  min_pressure_pa: 5000.0
  max_pressure_pa: 15000.0
  min_hold_s: 0.3
  max_hold_s: 2.0
  seed: 1
control:
  sample_time_s: 0.001          # PID and FOPID (MPC runs at the design model's 10 ms)
  duration_s: 4.0
  reference_pa: 10000.0         # target: the steady deformation at 10 kPa (101 mm)
  tuning_criterion: ITAE
  tune_gains: true              # false: use the pid and fopid gains below as given
  pid: {kp: 0.0, ki: 0.0, kd: 0.0, n: 100.0}              # zeros: tune from an IMC-style start
  fopid: {kp: 0.0, ki: 0.0, kd: 0.0, lam: 0.9, mu: 0.5}
  oustaloup: {omega_low_rad_s: 0.01, omega_high_rad_s: 1000.0, order: 5}
  mpc:
    prediction_horizon: 10
    control_horizon: 2
    output_weight: 1.0
    move_weight: 1.0e-11
    u_min: 0.0
    u_max: 30000.0
    du_max: 1000.0
