"""Names and sizes of the signals that cross the package's boundaries,
defined once: the station ports every station exports and the ground truth
every run reports (``docs/architecture.md``).

The station Diagram's ports (:mod:`softarm_drake.stations.interface`):

- input ``pressure_command`` (5, Pa): set-points for pea, b1, b2, b3, b4;
- outputs ``tip_measurement`` (3, m), ``tip_valid`` (1), ``tip_timestamp``
  (1, s): the camera; ``chamber_pressure`` (5, Pa): pressure readings.
"""

import dataclasses as dc

STATION_INPUTS = {"pressure_command": 5}
STATION_OUTPUTS = {"tip_measurement": 3, "tip_valid": 1, "tip_timestamp": 1, "chamber_pressure": 5}

#: controller inputs fed from the station outputs of the same name
MEASUREMENT_PORTS = ("tip_measurement", "tip_valid", "tip_timestamp")


@dc.dataclass(frozen=True)
class Signal:
    """One ground-truth signal: its name, width and where the simulated
    station reads it (system and output port)."""

    name: str
    size: int
    system: str
    port: str


#: The ground truth every run reports, defined once: the simulated station
#: logs these ports, the rig emulator publishes them, the summaries read them.
GROUND_TRUTH = (
    Signal("true_tip", 3, "arm", "tip_position"),
    Signal("configuration", 3, "arm", "configuration"),
    Signal("chamber_pressure", 5, "arm", "chamber_pressure"),
    Signal("valve_pressure", 5, "valves", "pressure"),
)
GROUND_TRUTH_NAMES = tuple(s.name for s in GROUND_TRUTH)

#: Ground truth a station has only when it holds an obstacle scene (a
#: tracking run): the least distance between the arm's body and the
#: obstacles (m; negative: penetration), from the station's body monitor.
#: NaN where no scene is held (the control test, a real rig).
SCENE_TRUTH = (Signal("body_clearance", 1, "body_monitor", "body_clearance"),)

#: every ground-truth signal a run can report
ALL_TRUTH = GROUND_TRUTH + SCENE_TRUTH
