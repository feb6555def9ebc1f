# Fault injection (docs/architecture.md): the camera loses every frame from 8 s to 11 s.
# After controller.measurement_timeout_s (1 s) without a valid frame the
# controller vents all channels to 0 Pa and latches the fault; the summary
# reports it and the command exits with code 3.
name: camera_dropout
camera:
  dropout_windows_s: [[8.0, 11.0]]
controller:
  measurement_timeout_s: 1.0
task:
  trials: 1
  trial_duration_s: 15.0
