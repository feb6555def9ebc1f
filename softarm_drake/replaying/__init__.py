"""Replaying recorded rig runs (``python -m softarm_drake.replay``,
``docs/rig.md``): a run log read back (:mod:`.record`), played behind the
station ports (:mod:`.station`) to a controller that is either the logged
commands (:mod:`.controller`) or the real one (``--rerun``, compared in
:mod:`.compare`), and every channel as CSV (:mod:`.export`)."""
