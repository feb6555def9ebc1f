# On-orbit configuration (docs/model.md): zero gravity. The static map was
# calibrated in the lab; without the arm's weight the PEAs extend less for the
# same pressure and bend more (no restoring gravity moment).
name: on_orbit
arm:
  gravity_m_s2: 0.0
task:
  trials: 10
