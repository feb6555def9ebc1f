"""The hardware-interface station: the rig behind LCM, with exactly the ports
of the simulated station (:data:`~softarm_drake.signals.STATION_INPUTS`,
:data:`~softarm_drake.signals.STATION_OUTPUTS`), so the controller Diagram is
the same (``tests/test_rig.py`` compares names and sizes). Protocol and
safety: ``docs/rig.md``.

Inside::

    rig_link           RigLink              rig messages -> station outputs; watchdog;
                                            pressure_command -> valve_command_t
    command_publisher  LcmPublisherSystem   valve_command_t -> SOFTARM_VALVE_COMMAND
    status_publisher   LcmPublisherSystem   status_t -> SOFTARM_CONTROLLER_STATUS

The publishers are Drake's, on a ``DrakeLcm``. RigLink receives through an
:class:`~softarm_drake.rig.transport.LcmBus` on the same URL, because a
DrakeLcm subscription keeps one message per channel and a burst would lose
messages (the module docstring there says more).

What the rig measures (chamber pressure readings, valve read-back) arrives
on the rig status channel; an emulator's ground truth, if one runs, on its
own channel. Both are returned per trial from
:meth:`RigStation.end_trial`, as the simulated station's loggers are:
not ports. Without an emulator the ground truth is ``none``, and every
figure that needs it is omitted, never made up.
"""

from __future__ import annotations

import dataclasses as dc
import math
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.lcm import DrakeLcm
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.lcm import LcmPublisherSystem

from softarm_drake.arm.params import derive_model
from softarm_drake.config.scenario import Scenario
from softarm_drake.rig import messages as m
from softarm_drake.rig import telemetry
from softarm_drake.rig.transport import LcmBus
from softarm_drake.stations.interface import GroundTruth, Station, TrialIndex
from softarm_drake.timeline import make_timeline

#: link states (the ``link_state`` output and the controller status message)
LINK_OK, LINK_FAULT = 0, 1


@dc.dataclass
class LinkState:
    """RigLink's abstract state: the latched fault (it outlives the trial),
    and the rig messages the outputs show (taken at each gate)."""

    fault: str = ""
    fault_time_s: float = math.nan
    frame: object = None  # the newest usable tip_measurement_t of the trial
    status: object = None  # the newest status_t of the trial


class RigLink(LeafSystem):
    """Translates between the rig's LCM messages and the station ports, and
    guards the link.

    .. pydrake_system::

        name: RigLink
        input_ports:
        - pressure_command
        output_ports:
        - tip_measurement
        - tip_valid
        - tip_timestamp
        - chamber_pressure
        - valve_command_message
        - controller_status_message
        - link_state

    - ``pressure_command`` (5, Pa): the controller's set-points.
    - ``tip_measurement`` (3, m), ``tip_valid`` (1), ``tip_timestamp``
      (1, s), ``chamber_pressure`` (5, Pa): as the simulated station.
      ``tip_valid`` is 0 for a dropout, an out-of-range frame, and from a
      link fault on.
    - ``valve_command_message`` (abstract ``valve_command_t``): the command,
      VENT from a link fault on.
    - ``controller_status_message`` (abstract ``status_t``).
    - ``link_state`` (2): [0 ok / 1 fault, fault time (s) or NaN].

    **Fresh frames only.** A frame is kept only when its sequence is newer
    than the newest one of the trial; a repeated or older message (a
    duplicate on the wire) never replaces it. The controller then also
    refuses a frame whose capture time is not later than the last it used.

    **Watchdog.** The gate (``rig.gate_lead_s`` before each control update)
    waits for the frame that update is due, at most ``rig.link_timeout_s``
    of wall time (``rig.startup_timeout_s`` for a trial's first frame), and
    takes the newest frame and status into the state the outputs show.
    Every message is checked once, when it arrives; a timeout, an
    out-of-range frame or a malformed status latches a fault at that gate:
    every later command on the wire is VENT, ``tip_valid`` is 0 (so the
    controller vents too), and the reason goes out on the controller status
    channel.
    """

    def __init__(self, *, scenario: Scenario, bus: LcmBus):
        super().__init__()
        self._rig = scenario.rig
        self._bus = bus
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
        self._cmd_in = self.DeclareVectorInputPort("pressure_command", 5)
        self._state = self.DeclareAbstractState(AbstractValue.Make(LinkState()))
        self.trial_index = TrialIndex(self)
        telemetry.declare_camera_outputs(self, self._shown, self.trial_index.ticket)
        # the outputs the station exports: no feedthrough
        state = {self.all_state_ticket(), self.trial_index.ticket}
        self.DeclareVectorOutputPort("chamber_pressure", 5, self._calc_pressure, state)
        self.DeclareAbstractOutputPort(
            "valve_command_message", lambda: AbstractValue.Make(m.valve_command_t()), self._calc_command
        )
        self.DeclareAbstractOutputPort(
            "controller_status_message", lambda: AbstractValue.Make(m.status_t()), self._calc_status
        )
        self.DeclareVectorOutputPort("link_state", BasicVector(2), self._calc_link, state)
        # the gate, in both modes: a control update acts on the frame it is
        # due (as a rig's controller triggered by frame arrival), never on a
        # stale one; in real time the wait is the frame's transport delay
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            c.period_s, c.offset_s - self._rig.gate_lead_s, self._gate
        )
        # the moment the command computed at t_k goes out (the publisher's slot)
        self.DeclarePeriodicPublishEvent(c.period_s, c.offset_s + self._rig.publish_delay_s, self._on_publish)
        # a trial starts: its frames and statuses cleared (a fault stays), and
        # the command in force from t = 0 (the controller's initial output) goes
        # out: the rig homes and starts the trial when it arrives
        self.DeclareInitializationUnrestrictedUpdateEvent(self._begin)
        self.DeclareInitializationPublishEvent(self._announce)
        # what has arrived, by trial: checked once, when it arrives
        self._frames: dict[int, m.tip_measurement_t] = {}  # trial -> newest frame
        self._telemetry: dict[int, dict] = {}  # trial -> {status sequence: status_t}
        self._truth: dict[int, dict] = {}  # trial -> {truth sequence: emulator_truth_t}
        self._final_status: set[int] = set()
        self._final_truth: set[int] = set()
        self._pending: dict[int, str] = {}  # trial -> a fault a handler found, latched by the next gate
        self.vented_trials: set[int] = set()  # trials a VENT command has gone out in
        bus.subscribe(self._rig.channels.tip_measurement, self._on_tip)
        bus.subscribe(self._rig.channels.rig_status, self._on_status)
        bus.subscribe(self._rig.channels.emulator_truth, self._on_truth)
        self.tip_messages_received = 0
        self.messages_undecodable = 0  # damaged or foreign messages dropped on the rig channels
        self.tip_messages_duplicate = 0  # repeated or older frames, never used
        self.tip_sequences: dict[int, set] = {}  # trial -> sequences received (loss = gaps)
        #: by trial: frame received -> the command that answers it published (wall)
        self.trial_latencies_s: dict[int, list] = {}
        self._tip_received_wall: dict[tuple[int, int], float] = {}

    # --- message handlers (run inside the bus's polls) ------------------------------
    def _on_tip(self, data: bytes) -> None:
        msg = m.decode(m.tip_measurement_t, data)
        if msg is None:
            self.messages_undecodable += 1  # not ours, or corrupt
            return
        self.tip_messages_received += 1
        if why := m.check_measurement(msg, self._rig, msg.trial):
            # a damaged frame is a fault of its trial, and never becomes the newest frame
            self._pending.setdefault(msg.trial, why)
            return
        newest = self._frames.get(msg.trial)
        if newest is not None and msg.sequence <= newest.sequence:
            self.tip_messages_duplicate += 1
            return
        if msg.sequence < 0:
            return
        self._frames[msg.trial] = msg
        self.tip_sequences.setdefault(msg.trial, set()).add(msg.sequence)
        self._tip_received_wall[(msg.trial, msg.sequence)] = m.wall_utime()

    def _on_status(self, data: bytes) -> None:
        msg = m.decode(m.status_t, data)
        if msg is None:
            self.messages_undecodable += 1
            return
        if why := m.check_status(msg, self._rig, msg.trial):
            self._pending.setdefault(msg.trial, why)
            return  # never kept: its telemetry cannot be trusted
        self._telemetry.setdefault(msg.trial, {})[msg.sequence] = msg
        if msg.final:
            self._final_status.add(msg.trial)
        if msg.state in (m.STATE_FAULT, m.STATE_VENTED):
            # the rig vented on its own (its watchdog, a rejected command, a
            # stop): the commands no longer reach the valves, whatever the reason
            what = "fault" if msg.state == m.STATE_FAULT else "vented"
            self._pending.setdefault(msg.trial, f"rig {what}: {msg.reason or 'no reason given'}")

    def _on_truth(self, data: bytes) -> None:
        msg = m.decode(m.emulator_truth_t, data)
        if msg is None or m.check_truth(msg):
            self.messages_undecodable += 1  # a damaged truth message is dropped: it is no measurement
            return
        self._truth.setdefault(msg.trial, {})[msg.sequence] = msg
        if msg.final:
            self._final_truth.add(msg.trial)

    # --- trial control (called by the station) --------------------------------------
    def open_trial(self, context, trial: int) -> None:
        """Before trial ``trial`` starts: refuse it when the link is down,
        forget anything received under its number (a rerun), and make it
        the trial in ``context``."""
        fault = self.fault(context)
        if fault:
            raise RuntimeError(f"the rig link is down ({fault}); no further trials")
        for store in (self._frames, self._telemetry, self._truth, self._pending):
            store.pop(trial, None)
        self._final_status.discard(trial)
        self._final_truth.discard(trial)
        self.vented_trials.discard(trial)
        self.trial_index.set(context, trial)

    def latch_external(self, context, reason: str) -> None:
        """Latch a fault found outside the Diagram (the station's end-of-trial wait)."""
        st = context.get_mutable_abstract_state(int(self._state)).get_mutable_value()
        if not st.fault:
            st.fault, st.fault_time_s = reason, context.get_time()

    def fault(self, context) -> str:
        return context.get_abstract_state(int(self._state)).get_value().fault

    def take_pending_fault(self, trial: int) -> str:
        """A fault a handler found in ``trial`` since the last gate ('' = none), cleared."""
        return self._pending.pop(trial, "")

    def tip_messages_missing(self) -> int:
        """Frames never received: gaps in each trial's sequence numbers."""
        return telemetry.frames_missing(self.tip_sequences.values())

    def wait_for_final(self, trial: int, timeout_s: float) -> bool:
        """Poll until the rig's final status of ``trial`` (and, when an
        emulator publishes its truth, the final truth) has come."""
        deadline = time.monotonic() + timeout_s
        while not self.final_received(trial) and time.monotonic() < deadline:
            self._bus.poll(10)
        return self.final_received(trial)

    def final_received(self, trial: int) -> bool:
        return trial in self._final_status and (trial not in self._truth or trial in self._final_truth)

    def messages(self, trial: int) -> tuple[list, list]:
        """What the rig sent of ``trial``: its statuses and emulator truth
        messages, each in sequence order."""
        status, truth = self._telemetry.get(trial, {}), self._truth.get(trial, {})
        return [status[k] for k in sorted(status)], [truth[k] for k in sorted(truth)]

    # --- events --------------------------------------------------------------------
    def _latch(self, state, t: float, reason: str) -> None:
        st = state.get_mutable_abstract_state(int(self._state)).get_mutable_value()
        if not st.fault:
            st.fault, st.fault_time_s = reason, t

    def _begin(self, context, state) -> None:
        st = context.get_abstract_state(int(self._state)).get_value()
        state.get_mutable_abstract_state(int(self._state)).set_value(
            LinkState(fault=st.fault, fault_time_s=st.fault_time_s)
        )

    def _announce(self, context) -> None:
        msg = self.GetOutputPort("valve_command_message").Eval(context)
        self._bus.publish(self._rig.channels.valve_command, msg.encode())

    def _gate(self, context, state) -> None:
        st = context.get_abstract_state(int(self._state)).get_value()
        if st.fault:
            return
        trial = self.trial_index.get(context)
        want = self._tl.nearest_control_update(context.get_time())
        timeout = self._rig.startup_timeout_s if want == 0 else self._rig.link_timeout_s
        deadline = time.monotonic() + timeout
        resend = time.monotonic() + 0.2

        def arrived():
            frame = self._frames.get(trial)
            return frame is not None and frame.sequence >= want

        while not arrived() and time.monotonic() < deadline:
            self._bus.poll(5)
            if trial in self._pending:
                break
            if time.monotonic() > resend:
                # UDP keeps no promise (and the trial's first command may go out
                # before the rig listens): repeat the command the awaited frame
                # follows until it comes; the rig ignores duplicates, and a
                # duplicate of the command it last acted on makes it repeat
                # its last frame (lost on the way back)
                msg = self.GetOutputPort("valve_command_message").Eval(context)
                self._bus.publish(self._rig.channels.valve_command, msg.encode())
                resend = time.monotonic() + 0.2
        self._bus.poll(0)  # what else has come (the status sent with the frame)
        new = state.get_mutable_abstract_state(int(self._state)).get_mutable_value()
        new.frame = self._frames.get(trial)
        statuses = self._telemetry.get(trial, {})
        new.status = statuses[max(statuses)] if statuses else None
        if pending := self.take_pending_fault(trial):
            self._latch(state, context.get_time(), pending)
        elif not arrived():
            self._latch(
                state,
                context.get_time(),
                f"lost link: no tip measurement {want} of trial {trial} within {timeout:g} s",
            )

    def _on_publish(self, context) -> None:
        """The command answering frame k goes out now: its latency, from the
        frame's arrival (wall clock) to the command's send stamp, as a
        replay of the run log measures it; and whether it is a VENT (the
        trial may then end: :meth:`RigStation.trial_fault`)."""
        trial = self.trial_index.get(context)
        seq = self.command_sequence(context.get_time())
        msg = self.GetOutputPort("valve_command_message").Eval(context)
        if msg.mode == m.MODE_VENT:
            self.vented_trials.add(trial)
        got = self._tip_received_wall.pop((trial, seq - 1), None)
        if got is not None:
            self.trial_latencies_s.setdefault(trial, []).append((msg.wall_utime - got) * 1e-6)

    # --- outputs (functions of the context) --------------------------------------------
    def _shown(self, context) -> tuple[np.ndarray, float, float]:
        """(position, valid, capture time) as the simulated camera shows
        them: the newest frame of this trial verbatim (a dropout frame too),
        NaN / 0 / -inf before the first frame and from a fault on."""
        st = context.get_abstract_state(int(self._state)).get_value()
        return telemetry.shown(st.frame, self._rig, self.trial_index.get(context), st.fault)

    def _calc_pressure(self, context, output):
        st = context.get_abstract_state(int(self._state)).get_value()
        status = st.status
        trial = self.trial_index.get(context)
        if status is not None and status.n > 0 and not m.check_status(status, self._rig, trial):
            output.SetFromVector(np.asarray(status.chamber_pressure_pa[-1], dtype=float))
        else:
            output.SetFromVector(np.full(5, np.nan))

    def command_sequence(self, t: float) -> int:
        """0 before the first update, k + 1 after update k."""
        return self._tl.control_updates_by(t)

    def _calc_command(self, context, output):
        st = context.get_abstract_state(int(self._state)).get_value()
        seq = self.command_sequence(context.get_time())
        cmd = self._cmd_in.Eval(context)
        bad = not np.all(np.isfinite(cmd)) or np.any(cmd < 0) or np.any(cmd > np.asarray(self._limits))
        trial = self.trial_index.get(context)
        shown = st.frame.sequence if telemetry.usable_frame(st.frame, self._rig, trial, st.fault) else -1
        output.set_value(
            m.make_command(
                t_s=0.0 if seq == 0 else self._tl.control_update_time(seq - 1),
                trial=trial,
                sequence=seq,
                measurement_sequence=shown,
                pressures=cmd,
                mode=m.MODE_VENT if (st.fault or bad) else m.MODE_PRESSURE,
                trial_end_s=self._trial_end,
            )
        )

    def _calc_status(self, context, output):
        st = context.get_abstract_state(int(self._state)).get_value()
        output.set_value(
            m.make_status(
                t_s=context.get_time(),
                trial=self.trial_index.get(context),
                sequence=self.command_sequence(context.get_time()),
                state=m.STATE_FAULT if st.fault else m.STATE_OK,
                reason=st.fault,
            )
        )

    def _calc_link(self, context, output):
        st = context.get_abstract_state(int(self._state)).get_value()
        output.SetFromVector([LINK_FAULT if st.fault else LINK_OK, st.fault_time_s])


class RigStation(Station):
    """The rig behind LCM (built by :func:`MakeRigStation`).

    Trials: re-homing is the rig's job. The first command of a trial
    (sequence 0, a new trial index) tells it to home and restart its trial
    clock (an emulator re-homes exactly as the simulation does). After the
    trial an END_TRIAL command asks for its final telemetry, which is the
    trial's ground truth; at the end of the run (and on any exit: the runner
    calls :meth:`finish` from a ``finally``) VENT and SHUTDOWN go out.

    Attributes beyond :class:`~.interface.Station`: ``bus`` (the
    :class:`~softarm_drake.rig.transport.LcmBus` it receives on), ``lcm`` (the
    ``DrakeLcm`` its publishers use), ``link`` (:class:`RigLink`),
    ``command_publisher``."""

    kind = "rig"
    faults_mid_trial = True  # a lost link ends the trial where it is lost

    def __init__(self, diagram, model, *, scenario: Scenario, bus, lcm, link: RigLink, command_publisher):
        super().__init__(diagram, model)
        self.bus = bus
        self.lcm = lcm
        self.link = link
        self.command_publisher = command_publisher
        self._rig = scenario.rig
        self._finished = False

    def _publish(self, msg) -> None:
        self.bus.publish(self._rig.channels.valve_command, msg.encode())

    def set_trial(self, root_context, trial: int) -> None:
        self.link.open_trial(self.link.GetMyMutableContextFromRoot(root_context), trial)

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
            # UDP keeps no promise: repeat END_TRIAL until the final telemetry (its answer) comes
            got = False
            deadline = time.monotonic() + timeout
            while not got and time.monotonic() < deadline:
                got = self.link.wait_for_final(trial, min(0.2, max(deadline - time.monotonic(), 0.0)))
                if not got:
                    self._publish(msg)
            if not got:
                self.link.latch_external(
                    self.link.GetMyMutableContextFromRoot(root_context),
                    f"lost link: no final rig status of trial {trial} within {timeout:g} s",
                )
        # what the rig said after the last gate (e.g. its final status: VENTED by its watchdog)
        if pending := self.link.take_pending_fault(trial):
            self.link.latch_external(self.link.GetMyMutableContextFromRoot(root_context), pending)
        # on the controller's log grid (the same period as the rig's
        # telemetry), NaN where telemetry never arrived (a lost link)
        return GroundTruth.from_telemetry(log_times, *self.link.messages(trial), t_end)

    def truth_so_far(self, root_context, trial: int, t_now: float, log_times):
        """The telemetry received so far: the lists of its messages are
        taken now (the bus's handlers run inside the simulator's steps, and
        a message is never changed once received), and assembled later."""
        statuses, truths = self.link.messages(trial)
        grid = np.array(log_times, dtype=float)
        return lambda: GroundTruth.from_telemetry(grid, statuses, truths, t_now)

    def fault(self, root_context) -> str:
        return self.link.fault(self.link.GetMyContextFromRoot(root_context))

    def trial_fault(self, root_context) -> str:
        """The link's fault once the trial's VENT command has gone out (the
        first publish slot after the fault latched): the trial ends vented."""
        ctx = self.link.GetMyContextFromRoot(root_context)
        return self.link.fault(ctx) if self.link.trial_index.get(ctx) in self.link.vented_trials else ""

    def trial_outcome(
        self, root_context, trial: int, t_end: float, vented: bool, reason: str, note: str = ""
    ) -> None:
        """The trial's outcome on the controller status channel (``final``):
        FAULT with the link's fault, VENTED with the controller's reason, or
        OK; ``note`` (the learning supervisor's verdict) follows the reason
        (:func:`~softarm_drake.rig.messages.outcome_reason`). The operator
        sees it; a replay of the log reads it."""
        fault = self.fault(root_context)
        state = m.STATE_FAULT if fault else (m.STATE_VENTED if vented else m.STATE_OK)
        text = m.outcome_reason(fault or reason or "", note)
        msg = m.make_status(t_s=t_end, trial=trial, sequence=-1, state=state, reason=text, final=True)
        self.bus.publish(self._rig.channels.controller_status, msg.encode())

    def finish(self, root_context) -> None:
        """VENT, then SHUTDOWN: the run is over (or being abandoned)."""
        if self._finished:
            return
        self._finished = True
        for mode in (m.MODE_VENT, m.MODE_SHUTDOWN):
            self._publish(
                m.make_command(
                    t_s=0.0, trial=0, sequence=-1, measurement_sequence=-1, pressures=np.zeros(5), mode=mode
                )
            )
        self.bus.drain()  # the last messages (the trial's outcome, these) into the run log

    def realtime_rate(self, requested: float) -> float:
        return requested if self._rig.lockstep else 1.0  # a real rig runs on the wall clock

    def trial_link(self, trial: int) -> dict | None:
        """The trial's command latency (wall, ms): from a frame's arrival to
        the command that answers it on the wire; the worst is what a rig's
        command watchdog (``rig.command_timeout_s``) sees."""
        lat = np.asarray(self.link.trial_latencies_s.get(trial, []), dtype=float) * 1e3
        if lat.size == 0:
            return {"commands": 0, "max_command_latency_ms": None, "median_command_latency_ms": None}
        return {
            "commands": int(lat.size),
            "max_command_latency_ms": float(lat.max()),
            "median_command_latency_ms": float(np.median(lat)),
        }

    def summary(self, trials) -> dict:
        link = self.link
        lat = np.asarray([v for per_trial in link.trial_latencies_s.values() for v in per_trial]) * 1e3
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
            "tip_messages_duplicate": link.tip_messages_duplicate,
        }


def MakeRigStation(scenario: Scenario, *, lcm: DrakeLcm | None = None, bus: LcmBus | None = None):
    """Build the hardware-interface station.

    Args:
        scenario: the loaded scenario (``rig`` section: LCM, channels, timing).
        lcm: the ``DrakeLcm`` the publishers use (default: one from ``scenario.rig.lcm``).
        bus: the :class:`~softarm_drake.rig.transport.LcmBus` RigLink
            receives on (default: one on the same URL).
    """
    r = scenario.rig
    lcm = lcm or DrakeLcm(r.lcm)
    bus = bus or LcmBus(r.lcm)
    c = scenario.controller
    builder = DiagramBuilder()
    link = builder.AddNamedSystem("rig_link", RigLink(scenario=scenario, bus=bus))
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
    builder.Connect(link.GetOutputPort("valve_command_message"), cmd_pub.get_input_port())
    builder.Connect(link.GetOutputPort("controller_status_message"), status_pub.get_input_port())
    builder.ExportInput(link.GetInputPort("pressure_command"), "pressure_command")
    for name in ("tip_measurement", "tip_valid", "tip_timestamp", "chamber_pressure"):
        builder.ExportOutput(link.GetOutputPort(name), name)
    diagram = builder.Build()
    diagram.set_name("station")
    return RigStation(
        diagram,
        derive_model(scenario.arm),
        scenario=scenario,
        bus=bus,
        lcm=lcm,
        link=link,
        command_publisher=cmd_pub,
    )
