"""The log station: a run log played back behind the station ports
(:data:`~softarm_drake.signals.STATION_INPUTS`,
:data:`~softarm_drake.signals.STATION_OUTPUTS`), so the controller Diagram
runs on a recorded rig run offline, unchanged.

What the controller is shown is exactly what it was shown live: each valve
command records the tip measurement its update used
(``measurement_sequence``, -1 for none), so the gate before update k shows
the frame command k + 1 names, through the same rule as the live link
(:func:`softarm_drake.rig.telemetry.shown`). Ground truth and the measured
signals come from the logged rig statuses and emulator truth
(:func:`softarm_drake.rig.telemetry.ground_truth_on`), the link's fault from
the controller's own statuses. The commands the Diagram computes are kept by
(trial, sequence), at the moment the live link would have sent them, for
:mod:`softarm_drake.replaying.rerun`.
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from softarm_drake.arm.params import derive_model
from softarm_drake.config.scenario import Scenario
from softarm_drake.rig import messages as m
from softarm_drake.rig import telemetry
from softarm_drake.stations.interface import GroundTruth, Station, TrialIndex
from softarm_drake.stations.log_record import RunRecord
from softarm_drake.timeline import make_timeline


@dc.dataclass(frozen=True)
class PlayerState:
    """LogPlayer's abstract state (one trial's; cleared when a trial starts)."""

    frame: object = None  # the tip_measurement_t shown (None: no frame)
    status: object = None  # the newest rig status at the gate
    #: sequence -> the 5 pressures the Diagram commanded, as the live link sent them
    computed: tuple = ()
    #: sequences of commands the log lacks (their frames are shown as none)
    missing: tuple = ()


class LogPlayer(LeafSystem):
    """The logged rig behind the station ports.

    .. pydrake_system::

        name: LogPlayer
        input_ports:
        - pressure_command
        output_ports:
        - tip_measurement
        - tip_valid
        - tip_timestamp
        - chamber_pressure

    Events: at each gate (``rig.gate_lead_s`` before a control update) the
    frame and status shown change; at each publish slot the command on
    ``pressure_command`` is kept (the trial's first, the one in force from
    its start, at its first gate), all in the Context's :class:`PlayerState`
    (:meth:`played`). The trial played is the Context's
    (:class:`~softarm_drake.stations.interface.TrialIndex`, ``trial_index``).
    """

    def __init__(self, *, scenario: Scenario, record: RunRecord):
        super().__init__()
        self._record = record
        self.trial_index = TrialIndex(self)
        self._rig = scenario.rig
        c = scenario.controller
        self._tl = self.timeline = make_timeline(
            scenario.simulation.time_step_s,
            scenario.camera,
            c.period_s,
            c.offset_s,
            scenario.simulation.log_period_s,
        )
        self._cmd_in = self.DeclareVectorInputPort("pressure_command", 5)
        self._state = self.DeclareAbstractState(AbstractValue.Make(PlayerState()))
        telemetry.declare_camera_outputs(self, self._shown, self.trial_index.ticket)
        self.DeclareVectorOutputPort(
            "chamber_pressure", 5, self._calc_pressure, {self.all_state_ticket(), self.trial_index.ticket}
        )
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            c.period_s, c.offset_s - self._rig.gate_lead_s, self._gate
        )
        # the publish slot, as an update (a publish may not change the state):
        # no control update falls on it, so the input is what the live link sent
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            c.period_s, c.offset_s + self._rig.publish_delay_s, self._on_publish
        )
        self.DeclareInitializationUnrestrictedUpdateEvent(self._reset)

    def played(self, context) -> PlayerState:
        """What the player did in the trial so far (frames shown, commands kept)."""
        return context.get_abstract_state(int(self._state)).get_value()

    def _reset(self, context, state) -> None:
        state.get_mutable_abstract_state(int(self._state)).set_value(PlayerState())

    def _keep(self, context, sequence: int) -> tuple:
        """The computed commands with the one on the input now as ``sequence``."""
        cmd = np.array(self._cmd_in.Eval(context), dtype=float)
        return (*self.played(context).computed, (sequence, cmd))

    def _gate(self, context, state) -> None:
        tr = self._record.trial(self.trial_index.get(context))
        k = self._tl.nearest_control_update(context.get_time())
        cmd = tr.commands.get(k + 1)
        old = self.played(context)
        computed = self._keep(context, 0) if k == 0 else old.computed  # the command in force from t = 0
        if cmd is None:
            missing = old.missing
            if tr.end_s is None or self._tl.control_update_time(k) + self._rig.publish_delay_s < tr.end_s:
                missing = (*missing, k + 1)
            new = PlayerState(computed=computed, missing=missing)
        else:
            new = PlayerState(
                frame=tr.frames.get(cmd.measurement_sequence) if cmd.measurement_sequence >= 0 else None,
                status=tr.status_before_command(k + 1),
                computed=computed,
                missing=old.missing,
            )
        state.get_mutable_abstract_state(int(self._state)).set_value(new)

    def _on_publish(self, context, state) -> None:
        seq = self._tl.control_updates_by(context.get_time())
        new = dc.replace(self.played(context), computed=self._keep(context, seq))
        state.get_mutable_abstract_state(int(self._state)).set_value(new)

    def _shown(self, context):
        st = context.get_abstract_state(int(self._state)).get_value()
        return telemetry.shown(st.frame, self._rig, self.trial_index.get(context), "")

    def _calc_pressure(self, context, output):
        status = context.get_abstract_state(int(self._state)).get_value().status
        # as the live link shows it: a reading it would refuse is no reading
        if status is not None and status.n > 0 and not m.check_status(status, self._rig, status.trial):
            output.SetFromVector(np.asarray(status.chamber_pressure_pa[-1], dtype=float))
        else:
            output.SetFromVector(np.full(5, np.nan))


class LogStation(Station):
    """A run log as a station (built by :func:`MakeLogStation`); ``player``
    is its :class:`LogPlayer`, ``record`` the :class:`RunRecord`.

    After each trial the player's kept commands and the commands the log
    lacks are collected (outside the Diagram, from the Context) into
    :attr:`computed` ((trial, sequence) -> 5 pressures) and
    :attr:`missing_commands` ([(trial, sequence)])."""

    kind = "log"
    faults_mid_trial = True  # as the live run: a logged fault ends the trial where the live one ended

    def __init__(self, diagram, model, *, record: RunRecord, player: LogPlayer, scenario):
        super().__init__(diagram, model)
        self.record = record
        self.player = player
        self._scenario = scenario
        self.computed: dict[tuple[int, int], np.ndarray] = {}
        self.missing_commands: list[tuple[int, int]] = []

    def set_trial(self, root_context, trial: int) -> None:
        if trial > len(self.record.trials):
            raise RuntimeError(f"the log holds {len(self.record.trials)} trial(s), not {trial}")

    def end_trial(self, root_context, trial: int, t_end: float, log_times) -> GroundTruth:
        ctx = self.player.GetMyContextFromRoot(root_context)
        played = self.player.played(ctx)
        self.computed.update({(trial, seq): cmd for seq, cmd in played.computed})
        tl, rig = self.player.timeline, self._scenario.rig
        seq = tl.control_updates_by(t_end)
        slot = tl.control_update_time(seq - 1) + rig.publish_delay_s if seq > 0 else math.nan
        if abs(t_end - slot) < 1e-9 and (trial, seq) not in self.computed:
            # a trial that ended early (the tracking goal held) ends on the publish slot: its
            # publish went out live, but the player's keep (an update) would come after the end
            self.computed[(trial, seq)] = np.array(self.player.get_input_port(0).Eval(ctx), dtype=float)
        self.missing_commands.extend((trial, seq) for seq in played.missing)
        tr = self.record.trial(trial)
        return GroundTruth.from_telemetry(log_times, tr.sorted_statuses(), tr.sorted_truths(), t_end)

    def truth_so_far(self, root_context, trial: int, t_now: float, log_times):
        tr = self.record.trial(trial)
        statuses, truths, grid = tr.sorted_statuses(), tr.sorted_truths(), np.array(log_times, dtype=float)
        return lambda: GroundTruth.from_telemetry(grid, statuses, truths, t_now)

    def _trial_log(self, root_context):
        """The log's record of the trial in ``root_context`` (None beyond the log's trials)."""
        k = self.player.trial_index.get(self.player.GetMyContextFromRoot(root_context))
        return self.record.trial(k) if k <= len(self.record.trials) else None

    def fault(self, root_context) -> str:
        tr = self._trial_log(root_context)
        return tr.link_fault() if tr is not None else ""

    def trial_fault(self, root_context) -> str:
        """The logged trial's link fault from the time the live trial ended
        (its END_TRIAL; a log without one: the scenario's trial length): the
        replayed trial ends where the live run ended it."""
        tr = self._trial_log(root_context)
        if tr is None:
            return ""
        end = tr.end_s if tr.end_s is not None else self._scenario.task.trial_duration_s
        return tr.link_fault() if root_context.get_time() >= end - 1e-9 else ""

    def realtime_rate(self, requested: float) -> float:
        return 0.0  # a log plays as fast as it can

    def summary(self, trials) -> dict:
        """The rig figures the live summary has, recomputed from the log."""
        rig = self._scenario.rig
        header = self.record.header
        played = self.record.trials[: len(trials)]
        lat = self.record.latencies_ms()
        missing = telemetry.frames_missing(tr.frames for tr in played)
        return {
            "lcm_url": header.get("lcm_url", rig.lcm.lcm_url),
            "channel_suffix": header.get("channel_suffix", rig.lcm.channel_suffix),
            "mode": "lockstep" if rig.lockstep else "real time",
            "channels": dc.asdict(rig.channels),
            "link_fault": next((tr.link_fault for tr in trials if tr.link_fault), None),
            "latency_ms": None
            if lat.size == 0
            else {"n": int(lat.size), "median": float(np.median(lat)), "p99": float(np.percentile(lat, 99))},
            "tip_messages_received": sum(tr.tip_messages for tr in played),
            "tip_messages_missing": missing,
            "tip_messages_duplicate": sum(tr.tip_duplicates for tr in played),
        }


def MakeLogStation(scenario: Scenario, record: RunRecord) -> LogStation:
    """The station that plays ``record`` (one trial of it per trial run)."""
    builder = DiagramBuilder()
    player = builder.AddNamedSystem("log_player", LogPlayer(scenario=scenario, record=record))
    builder.ExportInput(player.GetInputPort("pressure_command"), "pressure_command")
    for name in ("tip_measurement", "tip_valid", "tip_timestamp", "chamber_pressure"):
        builder.ExportOutput(player.GetOutputPort(name), name)
    diagram = builder.Build()
    diagram.set_name("station")
    return LogStation(diagram, derive_model(scenario.arm), record=record, player=player, scenario=scenario)
