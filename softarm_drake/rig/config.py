"""The ``rig`` section of a scenario: how the controller reaches the rig
(``docs/rig.md``). Channels and message types: :mod:`softarm_drake.rig.messages`.

Timeline of one control period (trial clock; k = 0, 1, ...)::

    t_k = controller.offset_s + k controller.period_s     controller update
    t_k - gate_lead_s      lockstep: wait for tip measurement k
    t_k + publish_delay_s  publish valve command k + 1 (computed at t_k)
    rig: frame k shown at t_k; command k + 1 applied from t_k on

The rig emulator publishes frame k when the camera shows it
(``camera.offset_s + camera.latency_s + k camera.period_s``); the scenario
check requires that to be ``t_k``, as on the rig, where the controller runs
when a frame arrives.
"""

import copy
import dataclasses as dc
import math

from pydrake.lcm import DrakeLcmParams

from softarm_drake.errors import require_positive

#: UDP multicast with ttl 0: this host only
DEFAULT_LCM_URL = "udpm://239.255.76.67:7667?ttl=0"


@dc.dataclass
class RigChannels:
    """LCM channel names."""

    valve_command: str = "SOFTARM_VALVE_COMMAND"
    """Controller -> rig: ``valve_command_t``."""

    tip_measurement: str = "SOFTARM_TIP_MEASUREMENT"
    """Rig -> controller: ``tip_measurement_t``."""

    rig_status: str = "SOFTARM_RIG_STATUS"
    """Rig -> controller: ``status_t`` (health, pressure readings, telemetry)."""

    controller_status: str = "SOFTARM_CONTROLLER_STATUS"
    """Controller -> rig and operators: ``status_t`` (health and the reason of a vent)."""

    bench_scene: str = "SOFTARM_BENCH_SCENE"
    """Rig -> controller: ``scene_t``, the obstacles the bench holds (optional;
    the emulator declares its scene while it waits for a trial)."""

    emulator_truth: str = "SOFTARM_EMULATOR_TRUTH"
    """Rig emulator -> anyone: ``emulator_truth_t`` (the simulation's ground
    truth; a real rig never publishes it)."""


@dc.dataclass
class RigConfig:
    """The hardware interface (used when ``station: rig``) and the rig emulator."""

    lcm: DrakeLcmParams = dc.field(default_factory=lambda: DrakeLcmParams(lcm_url=DEFAULT_LCM_URL))
    """Drake's LCM settings (``lcm_url``, ``channel_suffix``,
    ``defer_initialization``). The default URL is UDP multicast with ttl 0
    (this host only); ``--lcm-url`` overrides it. A channel suffix applies to
    every channel of every process that loads the same scenario."""

    channels: RigChannels = dc.field(default_factory=RigChannels)
    """LCM channel names."""

    lockstep: bool = True
    """True: controller and emulator advance together, one control period at
    a time (each waits for the other's message; reproducible, as fast as the
    machines allow, and equal to the pure simulation). False: both run in
    real time and take whatever message is newest (a real rig)."""

    link_timeout_s: float = 1.0
    """Wall-clock watchdog: no tip measurement (lockstep: the one awaited;
    real time: any) for this long is a lost link -> vent."""

    gate_lead_s: float = 0.001
    """Lockstep: how long before each control update the controller waits
    for its tip measurement (trial clock)."""

    publish_delay_s: float = 0.001
    """The valve command computed at t_k is published at t_k + this (the
    controller's compute and I/O slot; trial clock)."""

    workspace_min_m: list[float] = dc.field(default_factory=lambda: [-0.5, -0.5, 0.3])
    """A tip measurement outside [workspace_min_m, workspace_max_m] is out of
    range (a camera or link fault) -> vent."""

    workspace_max_m: list[float] = dc.field(default_factory=lambda: [0.5, 0.5, 1.2])
    """See workspace_min_m."""

    max_chamber_pressure_pa: float = 60000.0
    """A pressure reading above this (or below -max/10) is out of range -> vent."""

    startup_timeout_s: float = 30.0
    """How long the controller waits for the rig at each trial start (wall)."""

    scene_wait_s: float = 2.0
    """Tracking: how long the controller listens for the scene the bench
    declares (``SOFTARM_BENCH_SCENE``; the emulator declares its scene,
    a real rig may declare none) before it plans (wall; 0: do not listen)."""

    command_timeout_s: float = 0.5
    """The rig side's command watchdog (wall): during a trial, no valid
    command for this long vents the valves, on the serial bridge
    (``--command-timeout`` overrides it) and on the emulator in real time.
    The lockstep emulator waits ``link_timeout_s`` instead: its simulated arm
    does not move while it waits."""


def with_lcm_url(r: RigConfig, url: str) -> RigConfig:
    """``r`` with another LCM URL (the ``--lcm-url`` option)."""
    lcm = copy.copy(r.lcm)
    lcm.lcm_url = url
    return dc.replace(r, lcm=lcm)


def validate_rig(r: RigConfig) -> None:
    if not r.lcm.lcm_url or not isinstance(r.lcm.lcm_url, str):
        raise ValueError("rig.lcm.lcm_url must be a non-empty URL string")
    require_positive(
        r,
        (
            "link_timeout_s",
            "gate_lead_s",
            "publish_delay_s",
            "startup_timeout_s",
            "command_timeout_s",
            "max_chamber_pressure_pa",
        ),
        "rig",
    )
    require_positive(r, ("scene_wait_s",), "rig", allow_zero=True)
    for name in ("workspace_min_m", "workspace_max_m"):
        v = getattr(r, name)
        if len(v) != 3 or not all(math.isfinite(x) for x in v):
            raise ValueError(f"rig.{name} must be 3 finite numbers")
    if any(lo >= hi for lo, hi in zip(r.workspace_min_m, r.workspace_max_m, strict=True)):
        raise ValueError("rig.workspace_min_m must be below rig.workspace_max_m on every axis")
    names = list(dc.asdict(r.channels).values())
    if len(set(names)) != len(names) or not all(names):
        raise ValueError("rig.channels must be distinct, non-empty names")


def validate_rig_timing(scenario) -> None:
    """The lockstep timeline needs the frame shown at the control update
    and the gate and publish slots free of other events."""
    r, c, cam = scenario.rig, scenario.controller, scenario.camera
    shown = cam.offset_s + cam.latency_s
    if abs(cam.period_s - c.period_s) > 1e-12 or abs(shown - c.offset_s) > 1e-9:
        raise ValueError(
            "station 'rig' needs one camera frame per control update, shown when the controller runs: "
            f"camera.period_s ({cam.period_s}) == controller.period_s ({c.period_s}) and "
            f"camera.offset_s + camera.latency_s ({shown:g}) == controller.offset_s ({c.offset_s})"
        )
    if r.gate_lead_s >= c.offset_s or r.publish_delay_s >= c.period_s - r.gate_lead_s:
        raise ValueError("rig.gate_lead_s and rig.publish_delay_s must fit within one control period")
    h = scenario.simulation.time_step_s
    if h > 0 and (r.publish_delay_s >= 0.5 * h or r.gate_lead_s >= 0.5 * h):
        raise ValueError(
            f"rig.gate_lead_s and rig.publish_delay_s must be below half the physics step ({0.5 * h:g} s), "
            "so the command lands before the valves' next tick"
        )
