"""The hardware-interface station: the rig behind LCM, with
exactly the ports of the simulated station
(:data:`~softarm_drake.stations.sim.STATION_INPUTS`,
:data:`~softarm_drake.stations.sim.STATION_OUTPUTS`), so the controller
diagram is the same (``tests/test_rig.py`` compares names and sizes).

Inside (Drake's LCM systems on one ``DrakeLcm`` whose URL is
``scenario.rig.lcm``)::

    lcm_interface      LcmInterfaceSystem   pumps LCM into the subscribers each step
    tip_subscriber     LcmSubscriberSystem  SOFTARM_TIP_MEASUREMENT -> tip_measurement_t
    status_subscriber  LcmSubscriberSystem  SOFTARM_RIG_STATUS -> status_t
    rig_link           RigLink              messages -> station outputs; watchdog;
                                            pressure_command -> valve_command_t
    command_publisher  LcmPublisherSystem   valve_command_t -> SOFTARM_VALVE_COMMAND
    status_publisher   LcmPublisherSystem   status_t -> SOFTARM_CONTROLLER_STATUS

The rig's telemetry (pressure readings; an emulator's ground truth) arrives
in batches on the status channel and is returned per trial as the run's
ground truth (:meth:`HardwareStation.end_trial`), as the simulated station's
loggers are: not ports.
"""

from __future__ import annotations

import dataclasses as dc
import math
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.lcm import DrakeLcm
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.lcm import LcmInterfaceSystem, LcmPublisherSystem, LcmSubscriberSystem

from softarm_drake.arm.params import derive_model
from softarm_drake.config.scenario import Scenario
from softarm_drake.rig import messages as m
from softarm_drake.signals import GROUND_TRUTH
from softarm_drake.stations.interface import GroundTruth, Station
from softarm_drake.timeline import make_timeline

#: link states (the ``link_state`` output and the controller status message)
LINK_OK, LINK_FAULT = 0, 1


@dc.dataclass
class LinkState:
    """RigLink's abstract state: the trial and the latched fault."""

    trial: int = 0
    fault: str = ""
    fault_time_s: float = math.nan


class RigLink(LeafSystem):
    """Translates between the rig's LCM messages and the station ports, and
    guards the link.

    .. pydrake_system::

        name: RigLink
        input_ports:
        - tip_message
        - status_message
        - pressure_command
        output_ports:
        - tip_measurement
        - tip_valid
        - tip_timestamp
        - chamber_pressure
        - valve_command_message
        - controller_status_message
        - link_state

    - ``tip_message`` / ``status_message`` (abstract): from the subscribers.
    - ``pressure_command`` (5, Pa): the controller's set-points.
    - ``tip_measurement`` (3, m), ``tip_valid`` (1), ``tip_timestamp``
      (1, s), ``chamber_pressure`` (5, Pa): as the simulated station.
      ``tip_valid`` is 0 for a dropout, an out-of-range message, a message
      of another trial, and from a link fault on.
    - ``valve_command_message`` (abstract ``valve_command_t``): the command,
      VENT from a link fault on.
    - ``controller_status_message`` (abstract ``status_t``).
    - ``link_state`` (2): [0 ok / 1 fault, fault time (s) or NaN].

    Watchdog: the gate (``rig.gate_lead_s`` before each control update)
    waits for the tip measurement that update is due, at most
    ``rig.link_timeout_s`` of wall time (``rig.startup_timeout_s`` for the
    first frame of a trial). Every message is checked once, when it
    arrives; a timeout, an out-of-range message or a malformed status
    latches a fault at that gate: every later command on the wire is VENT,
    ``tip_valid`` is 0 (so the controller vents too), and the reason goes
    out on the controller status channel.
    """

    def __init__(self, *, scenario: Scenario, lcm: DrakeLcm):
        super().__init__()
        self._rig = scenario.rig
        self._lcm = lcm
        c = scenario.controller
        self._tl = make_timeline(
            scenario.simulation.time_step_s,
            scenario.camera,
            c.period_s,
            c.offset_s,
            scenario.simulation.log_period_s,
        )
        self._limits = list(c.pressure_limit_pa)
        self._trial_end = float(scenario.task.trial_duration_s)
        self._tip_in = self.DeclareAbstractInputPort("tip_message", AbstractValue.Make(m.tip_measurement_t()))
        self._status_in = self.DeclareAbstractInputPort("status_message", AbstractValue.Make(m.status_t()))
        self._cmd_in = self.DeclareVectorInputPort("pressure_command", 5)
        self._state = self.DeclareAbstractState(AbstractValue.Make(LinkState()))
        self.DeclareVectorOutputPort("tip_measurement", 3, self._calc_tip)
        self.DeclareVectorOutputPort("tip_valid", 1, self._calc_valid)
        self.DeclareVectorOutputPort("tip_timestamp", 1, self._calc_stamp)
        self.DeclareVectorOutputPort("chamber_pressure", 5, self._calc_pressure)
        self.DeclareAbstractOutputPort(
            "valve_command_message", lambda: AbstractValue.Make(m.valve_command_t()), self._calc_command
        )
        self.DeclareAbstractOutputPort(
            "controller_status_message", lambda: AbstractValue.Make(m.status_t()), self._calc_status
        )
        self.DeclareVectorOutputPort("link_state", BasicVector(2), self._calc_link)
        # the gate, in both modes: a control update acts on the frame it is
        # due (as a rig's controller triggered by frame arrival), never on a
        # stale one; in real time the wait is the frame's transport delay
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            c.period_s, c.offset_s - self._rig.gate_lead_s, self._gate
        )
        # raw subscriptions: what has arrived (the subscribers hold the newest)
        self._seen_tip: tuple[int, int] = (-1, -1)  # (trial, sequence)
        self._telemetry: dict[int, m.status_t] = {}
        self._final_trial = -1
        self._trial = 0  # the trial the raw handlers check messages against
        # a fault found by a raw handler, latched by the next gate: every
        # message is checked once, when it arrives, whatever the timing
        self._pending_fault = ""
        lcm.Subscribe(self._rig.channels.tip_measurement, self._on_tip)
        lcm.Subscribe(self._rig.channels.rig_status, self._on_status)
        self.tip_messages_received = 0
        self.tip_sequences: dict[int, set] = {}  # trial -> sequences received (loss = gaps)
        self.latencies_s: list[float] = []  # measurement received -> command published (wall)
        self._tip_received_wall: dict[tuple[int, int], float] = {}

    # --- raw LCM handlers (run inside HandleSubscriptions) ----------------------------
    def _on_tip(self, data: bytes) -> None:
        try:
            msg = m.tip_measurement_t.decode(data)
        except ValueError:
            return  # a foreign or corrupt message: the subscriber system rejects it too
        if msg.trial == self._trial and (why := m.check_measurement(msg, self._rig, self._trial)):
            self._pending_fault = self._pending_fault or why
        self._seen_tip = (msg.trial, msg.sequence)
        self.tip_messages_received += 1
        self.tip_sequences.setdefault(msg.trial, set()).add(msg.sequence)
        self._tip_received_wall[(msg.trial, msg.sequence)] = time.perf_counter()

    def _on_status(self, data: bytes) -> None:
        try:
            msg = m.status_t.decode(data)
        except ValueError:
            return
        self._telemetry.setdefault(msg.trial, {})[msg.sequence] = msg
        if msg.final:
            self._final_trial = max(self._final_trial, msg.trial)
        if msg.state == m.STATE_FAULT and msg.reason:
            self._pending_fault = self._pending_fault or f"rig reports: {msg.reason}"
        elif why := m.check_status(msg, self._rig, self._trial):
            self._pending_fault = self._pending_fault or why

    # --- trial control (called by the trial runner) -------------------------------
    def start_trial(self, context, trial: int) -> None:
        st = context.get_mutable_abstract_state(int(self._state)).get_mutable_value()
        if st.fault:
            raise RuntimeError(f"the rig link is down ({st.fault}); no further trials")
        st.trial = self._trial = int(trial)
        self._telemetry.pop(trial, None)

    def latch_external(self, context, reason: str) -> None:
        """Latch a fault found outside the Diagram (the trial runner's end-of-trial wait)."""
        st = context.get_mutable_abstract_state(int(self._state)).get_mutable_value()
        if not st.fault:
            st.fault, st.fault_time_s = reason, context.get_time()

    def fault(self, context) -> str:
        return context.get_abstract_state(int(self._state)).get_value().fault

    def tip_messages_missing(self) -> int:
        """Frames never received: gaps in each trial's sequence numbers."""
        return sum(max(seqs) + 1 - len(seqs) for seqs in self.tip_sequences.values() if seqs)

    def wait_for_final_status(self, trial: int, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while self._final_trial < trial and time.monotonic() < deadline:
            self._lcm.HandleSubscriptions(10)
        return self._final_trial >= trial

    def truth_logs(self, trial: int, t_end: float):
        """The rig's telemetry of ``trial``: (t (n,), {signal: (n, size)})."""
        msgs = [self._telemetry.get(trial, {})[s] for s in sorted(self._telemetry.get(trial, {}))]
        t = np.array([v for msg in msgs for v in msg.t_s], dtype=float)
        keep = t <= t_end + 1e-9
        out = {}
        for s in GROUND_TRUTH:
            rows = [r for msg in msgs for r in getattr(msg, m.TELEMETRY_FIELDS[s.name])]
            out[s.name] = np.asarray(rows, dtype=float).reshape(-1, s.size)[keep]
        return t[keep], out

    # --- events --------------------------------------------------------------------
    def _latch(self, state, t: float, reason: str) -> None:
        st = state.get_mutable_abstract_state(int(self._state)).get_mutable_value()
        if not st.fault:
            st.fault, st.fault_time_s = reason, t

    def _gate(self, context, state) -> None:
        st = context.get_abstract_state(int(self._state)).get_value()
        if st.fault:
            return
        want = (st.trial, self._tl.nearest_control_update(context.get_time()))
        timeout = self._rig.startup_timeout_s if want[1] == 0 else self._rig.link_timeout_s
        deadline = time.monotonic() + timeout
        resend = time.monotonic() + 0.2
        while self._seen_tip != want and time.monotonic() < deadline:
            self._lcm.HandleSubscriptions(5)
            if self._pending_fault:
                break
            if time.monotonic() > resend:
                # UDP keeps no promise (and the trial's first command may go out
                # before the rig listens): repeat the command the awaited frame
                # follows until it comes; the rig ignores duplicates, and a
                # duplicate of the command it last acted on makes it repeat
                # its last frame (lost on the way back)
                msg = self.GetOutputPort("valve_command_message").Eval(context)
                self._lcm.Publish(self._rig.channels.valve_command, msg.encode())
                resend = time.monotonic() + 0.2
        if self._pending_fault:
            self._latch(state, context.get_time(), self._pending_fault)
        elif self._seen_tip != want:
            self._latch(
                state,
                context.get_time(),
                f"lost link: no tip measurement {want[1]} of trial {want[0]} within {timeout:g} s",
            )

    # --- outputs -------------------------------------------------------------------
    def _shown(self, context) -> tuple[np.ndarray, float, float]:
        """(position, valid, capture time) as the simulated camera shows
        them: the newest frame of this trial verbatim (a dropout frame too),
        NaN / 0 / -inf before the first frame and from a fault on."""
        st = context.get_abstract_state(int(self._state)).get_value()
        tip = self._tip_in.Eval(context)
        if st.fault or tip.trial != st.trial or m.check_measurement(tip, self._rig, st.trial):
            return np.full(3, np.nan), 0.0, -np.inf
        return np.asarray(tip.position_m, dtype=float), 1.0 if tip.valid else 0.0, float(tip.capture_time_s)

    def _calc_tip(self, context, output):
        output.SetFromVector(self._shown(context)[0])

    def _calc_valid(self, context, output):
        output.SetFromVector([self._shown(context)[1]])

    def _calc_stamp(self, context, output):
        output.SetFromVector([self._shown(context)[2]])

    def _calc_pressure(self, context, output):
        status = self._status_in.Eval(context)
        st = context.get_abstract_state(int(self._state)).get_value()
        if status.trial == st.trial and status.n > 0 and not m.check_status(status, self._rig, st.trial):
            output.SetFromVector(np.asarray(status.chamber_pressure_pa[-1], dtype=float))
        else:
            output.SetFromVector(np.full(5, np.nan))

    def command_sequence(self, t: float) -> int:
        """0 before the first update, k + 1 after update k."""
        return self._tl.control_updates_by(t)

    def _calc_command(self, context, output):
        st = context.get_abstract_state(int(self._state)).get_value()
        t = context.get_time()
        seq = self.command_sequence(t)
        cmd = self._cmd_in.Eval(context)
        bad = not np.all(np.isfinite(cmd)) or np.any(cmd < 0) or np.any(cmd > np.asarray(self._limits))
        mode = m.MODE_VENT if (st.fault or bad) else m.MODE_PRESSURE
        msg = m.make_command(
            t_s=0.0 if seq == 0 else self._tl.control_update_time(seq - 1),
            trial=st.trial,
            sequence=seq,
            measurement_sequence=seq - 1,
            pressures=cmd,
            mode=mode,
            trial_end_s=self._trial_end,
        )
        got = self._tip_received_wall.pop((st.trial, seq - 1), None)
        if got is not None:
            self.latencies_s.append(time.perf_counter() - got)
        output.set_value(msg)

    def _calc_status(self, context, output):
        st = context.get_abstract_state(int(self._state)).get_value()
        output.set_value(
            m.make_status(
                t_s=context.get_time(),
                trial=st.trial,
                sequence=self.command_sequence(context.get_time()),
                state=m.STATE_FAULT if st.fault else m.STATE_OK,
                reason=st.fault,
            )
        )

    def _calc_link(self, context, output):
        st = context.get_abstract_state(int(self._state)).get_value()
        output.SetFromVector([LINK_FAULT if st.fault else LINK_OK, st.fault_time_s])


class HardwareStation(Station):
    """The rig behind LCM (built by :func:`MakeHardwareStation`).

    Trials: re-homing is the rig's job. The first command of a trial
    (sequence 0, a new trial index) tells it to home and restart its trial
    clock (an emulator re-homes exactly as the simulation does). After the
    trial an END_TRIAL command asks for the final telemetry, which is the
    trial's ground truth; SHUTDOWN ends the run.

    Attributes beyond :class:`~.interface.Station`: ``lcm`` (the
    ``DrakeLcm``), ``link`` (:class:`RigLink`), ``command_publisher``."""

    kind = "rig"

    def __init__(
        self, diagram, model, *, scenario: Scenario, lcm: DrakeLcm, link: RigLink, command_publisher
    ):
        super().__init__(diagram, model)
        self.lcm = lcm
        self.link = link
        self.command_publisher = command_publisher
        self._rig = scenario.rig

    def _publish(self, msg) -> None:
        self.lcm.Publish(self._rig.channels.valve_command, msg.encode())

    def start_trial(self, root_context, trial: int) -> None:
        self.link.start_trial(self.link.GetMyMutableContextFromRoot(root_context), trial)

    def after_initialize(self, root_context, trial: int) -> None:
        # the command in force from t = 0 (the controller's initial output):
        # the rig homes and starts the trial when it arrives
        pub = self.command_publisher
        pub.ForcedPublish(pub.GetMyContextFromRoot(root_context))

    def end_trial(self, root_context, trial: int, t_end: float, log_times) -> GroundTruth:
        msg = m.make_command(
            t_s=t_end,
            trial=trial,
            sequence=-1,
            measurement_sequence=-1,
            pressures=np.zeros(5),
            mode=m.MODE_END_TRIAL,
        )
        self._publish(msg)
        if not self.fault(root_context):
            timeout = self._rig.link_timeout_s
            # UDP keeps no promise: repeat END_TRIAL until the final status (its answer) comes
            got = False
            deadline = time.monotonic() + timeout
            while not got and time.monotonic() < deadline:
                got = self.link.wait_for_final_status(trial, min(0.2, max(deadline - time.monotonic(), 0.0)))
                if not got:
                    self._publish(msg)
            if not got:
                self.link.latch_external(
                    self.link.GetMyMutableContextFromRoot(root_context),
                    f"lost link: no final rig status of trial {trial} within {timeout:g} s",
                )
        # on the controller's log grid (the same period as the rig's
        # telemetry), NaN where telemetry never arrived (a lost link)
        grid = np.asarray(log_times, dtype=float)
        t, logs = self.link.truth_logs(trial, t_end)
        signals = {}
        idx = np.searchsorted(grid, t - 1e-9)
        ok = (idx < len(grid)) & (np.abs(grid[np.minimum(idx, max(len(grid) - 1, 0))] - t) < 1e-6)
        for s in GROUND_TRUTH:
            full = np.full((len(grid), s.size), np.nan)
            full[idx[ok]] = logs[s.name][ok]
            signals[s.name] = full
        return GroundTruth(grid.copy(), signals, "emulator")

    def fault(self, root_context) -> str:
        return self.link.fault(self.link.GetMyContextFromRoot(root_context))

    def finish(self, root_context) -> None:
        self._publish(
            m.make_command(
                t_s=0.0,
                trial=0,
                sequence=-1,
                measurement_sequence=-1,
                pressures=np.zeros(5),
                mode=m.MODE_SHUTDOWN,
            )
        )

    def realtime_rate(self, requested: float) -> float:
        return requested if self._rig.lockstep else 1.0  # a real rig runs on the wall clock

    def summary(self, trials) -> dict:
        link = self.link
        lat = np.asarray(link.latencies_s) * 1e3
        return {
            "lcm_url": self._rig.lcm.lcm_url,
            "channel_suffix": self._rig.lcm.channel_suffix,
            "mode": "lockstep" if self._rig.lockstep else "real time",
            "channels": dc.asdict(self._rig.channels),
            "link_fault": next((tr.link_fault for tr in trials if tr.link_fault), None),
            "latency_ms": None
            if lat.size == 0
            else {"n": int(lat.size), "median": float(np.median(lat)), "p99": float(np.percentile(lat, 99))},
            "tip_messages_received": link.tip_messages_received,
            "tip_messages_missing": link.tip_messages_missing(),
        }


def MakeHardwareStation(scenario: Scenario, *, lcm: DrakeLcm | None = None) -> HardwareStation:
    """Build the hardware-interface station.

    Args:
        scenario: the loaded scenario (``rig`` section: LCM, channels, timing).
        lcm: an existing ``DrakeLcm`` (default: one from ``scenario.rig.lcm``).
    """
    r = scenario.rig
    lcm = lcm or DrakeLcm(r.lcm)
    c = scenario.controller
    builder = DiagramBuilder()
    builder.AddNamedSystem("lcm_interface", LcmInterfaceSystem(lcm))
    tip_sub = builder.AddNamedSystem(
        "tip_subscriber", LcmSubscriberSystem.Make(r.channels.tip_measurement, m.tip_measurement_t, lcm)
    )
    status_sub = builder.AddNamedSystem(
        "status_subscriber", LcmSubscriberSystem.Make(r.channels.rig_status, m.status_t, lcm)
    )
    link = builder.AddNamedSystem("rig_link", RigLink(scenario=scenario, lcm=lcm))
    publish_at = c.offset_s + r.publish_delay_s
    cmd_pub, status_pub = (
        builder.AddNamedSystem(
            name,
            LcmPublisherSystem.Make(
                channel, lcm_type, lcm, publish_period=c.period_s, publish_offset=publish_at
            ),
        )
        for name, channel, lcm_type in (
            ("command_publisher", r.channels.valve_command, m.valve_command_t),
            ("status_publisher", r.channels.controller_status, m.status_t),
        )
    )
    builder.Connect(tip_sub.get_output_port(), link.GetInputPort("tip_message"))
    builder.Connect(status_sub.get_output_port(), link.GetInputPort("status_message"))
    builder.Connect(link.GetOutputPort("valve_command_message"), cmd_pub.get_input_port())
    builder.Connect(link.GetOutputPort("controller_status_message"), status_pub.get_input_port())
    builder.ExportInput(link.GetInputPort("pressure_command"), "pressure_command")
    for name in ("tip_measurement", "tip_valid", "tip_timestamp", "chamber_pressure"):
        builder.ExportOutput(link.GetOutputPort(name), name)
    diagram = builder.Build()
    diagram.set_name("station")
    return HardwareStation(
        diagram, derive_model(scenario.arm), scenario=scenario, lcm=lcm, link=link, command_publisher=cmd_pub
    )
