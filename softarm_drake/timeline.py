"""The event timeline shared by the Drake diagram and the batch simulator.

Physics (valves and plant) advance in discrete ticks of ``h`` at
``(n + 1/2) h``; every digital event (camera capture, control update,
logging) happens on the grid ``m h``. Staggering the two makes the order of
events explicit and free of floating-point ties, so the batch simulator can
reproduce a Drake run exactly:

* at grid time ``n h``: the camera captures the tip as left by the last tick;
  the controller reads the newest frame whose capture time + latency <= now;
  all simultaneous digital events read the state from before that instant
  (Drake's semantics);
* at ``(n + 1/2) h``: valves move toward the command, the plant integrates one
  RK4 step with the valve pressures from before the tick.

Sampling the command at the half-ticks makes the discrete scheme lag the
continuous systems (``time_step_s: 0``) by half a tick, 12.5 ms: shifted by
it, the two agree to < 0.1 mm (tested); unshifted, the difference is up to
~1.5 mm during the fastest open-loop moves and nothing at rest.

Periods and offsets of the digital events must be integer multiples of ``h``;
:func:`make_timeline` says which one is not.
"""

from __future__ import annotations

import dataclasses as dc
import math


@dc.dataclass(frozen=True)
class Timeline:
    """Integer tick counts of the digital events (see module docstring)."""

    h: float
    camera_period: int
    camera_offset: int
    control_period: int
    control_offset: int
    log_period: int

    def is_camera_tick(self, n: int) -> bool:
        return n >= self.camera_offset and (n - self.camera_offset) % self.camera_period == 0

    def is_control_tick(self, n: int) -> bool:
        return n >= self.control_offset and (n - self.control_offset) % self.control_period == 0

    def is_log_tick(self, n: int) -> bool:
        return n % self.log_period == 0

    def control_update_time(self, k: int) -> float:
        """t_k: the time of the k-th control update (k = 0, 1, ...)."""
        return (self.control_offset + k * self.control_period) * self.h

    def nearest_control_update(self, t: float) -> int:
        """k of the control update nearest ``t``."""
        return int(round((t / self.h - self.control_offset) / self.control_period))

    def control_updates_by(self, t: float) -> int:
        """How many control updates have happened by ``t`` (one at ``t`` counts)."""
        if t < self.control_update_time(0) - 1e-9:
            return 0
        return int(math.floor((t / self.h - self.control_offset) / self.control_period + 1e-6)) + 1


def _ticks(value: float, h: float, name: str) -> int:
    n = value / h
    if abs(n - round(n)) > 1e-6:
        raise ValueError(
            f"{name} = {value} s is not a multiple of the plant time step {h} s; "
            "choose simulation.time_step_s that divides it"
        )
    return int(round(n))


def make_timeline(h, camera, controller_period, controller_offset, log_period) -> Timeline:
    """Build and validate a :class:`Timeline` (``camera`` is CameraParams)."""
    if not (h > 0 and math.isfinite(h)):
        raise ValueError(f"simulation.time_step_s must be > 0, got {h!r}")
    return Timeline(
        h=h,
        camera_period=_ticks(camera.period_s, h, "camera.period_s"),
        camera_offset=_ticks(camera.offset_s, h, "camera.offset_s"),
        control_period=_ticks(controller_period, h, "controller.period_s"),
        control_offset=_ticks(controller_offset, h, "controller.offset_s"),
        log_period=_ticks(log_period, h, "simulation.log_period_s"),
    )
