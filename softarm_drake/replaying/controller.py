"""The logged commands as a controller: the valve commands of a run log
played back with the controller's ports and timing, so the trial runner and
its loggers rebuild the live run's logs from the log alone (``replay``
without ``--rerun``)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from softarm_drake.controllers import output_stage as stage
from softarm_drake.controllers.open_loop import OpenLoopController
from softarm_drake.rig import messages as m
from softarm_drake.stations.interface import TrialIndex
from softarm_drake.stations.log_record import RunRecord

#: the controller's reason codes by their text (the outcome message carries the text)
REASON_CODES = {text: code for code, text in stage.REASON_TEXT.items()}


class LoggedCommands(OpenLoopController, LeafSystem):
    """The logged valve commands with the controllers' ports.

    .. pydrake_system::

        name: LoggedCommands
        input_ports:
        - tip_measurement
        - tip_valid
        - tip_timestamp
        - target
        output_ports:
        - pressure_command
        - status

    The inputs are there for the wiring only. ``pressure_command`` is
    command 0 of the trial from its start and command k + 1 from control
    update k on (the controllers' periodic update, same period and offset),
    as the live controller's output was. ``status`` is [vented, reason code]
    of the trial's recorded outcome. The trial played is the Context's
    (:class:`~softarm_drake.stations.interface.TrialIndex`, ``trial_index``).
    """

    def __init__(
        self,
        *,
        record: RunRecord,
        timeline,
        period_s: float,
        offset_s: float,
        design_for=None,
    ):
        super().__init__()
        self._record = record
        self.trial_index = TrialIndex(self)
        self._design_for = design_for
        self._tl = timeline  # the log's (:func:`softarm_drake.timeline.make_timeline`)
        for name, size in (("tip_measurement", 3), ("tip_valid", 1), ("tip_timestamp", 1), ("target", 3)):
            self.DeclareVectorInputPort(name, size)
        self._cmd = self.DeclareDiscreteState(np.zeros(5))
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, offset_s, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._start)
        self.DeclareVectorOutputPort(
            "pressure_command", 5, self._calc_command, {self.discrete_state_ticket(self._cmd)}
        )
        # the recorded outcome of the trial being replayed: no input enters it
        self.DeclareVectorOutputPort(
            "status", 2, self._calc_status, {self.all_sources_except_input_ports_ticket()}
        )

    def _trial(self, context):
        """The trial log being replayed (None: the log lacks it)."""
        k = self.trial_index.get(context)
        return self._record.trial(k) if k <= len(self._record.trials) else None

    def _command(self, context, sequence: int, previous) -> np.ndarray:
        tr = self._trial(context)
        cmd = None if tr is None else tr.commands.get(sequence)
        return previous if cmd is None else np.asarray(cmd.pressure_pa, dtype=float)

    def _start(self, context, state) -> None:
        state.get_mutable_vector(int(self._cmd)).SetFromVector(self._command(context, 0, np.zeros(5)))

    def _update(self, context, state) -> None:
        k = self._tl.nearest_control_update(context.get_time())
        previous = np.array(context.get_discrete_state(self._cmd).get_value())
        state.get_mutable_vector(int(self._cmd)).SetFromVector(self._command(context, k + 1, previous))

    def _calc_command(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._cmd).get_value())

    def _outcome(self, context) -> tuple[float, int]:
        tr = self._trial(context)
        if tr is None or tr.outcome is None or tr.outcome.state == m.STATE_OK:
            return 0.0, stage.REASON_NONE
        return 1.0, REASON_CODES.get(m.split_outcome(tr.outcome.reason)[0], stage.REASON_NONE)

    def _calc_status(self, context, output):
        output.SetFromVector(list(self._outcome(context)))

    # --- what the trial runner reads of a controller -------------------------------------
    def feedback_state(self, context) -> stage.FeedbackState:
        fb = stage.FeedbackState.initial(1)
        vented, reason = self._outcome(context)
        fb.vented[0], fb.reason[0] = vented, reason
        return fb

    def learning_report(self, context) -> dict:
        """What the log says of the learning supervisor in this trial: its
        verdict, carried by the trial's final controller status (the rest of
        the live report lives in the controller's state, which no log holds)."""
        tr = self._trial(context)
        note = m.split_outcome(tr.outcome.reason)[1] if tr is not None and tr.outcome is not None else ""
        return {"event": note, "from_log": True}

    def design_for(self, target):
        """The controller's learning design (the summary reports its contraction)."""
        if self._design_for is None:
            raise RuntimeError("no controller design to report")
        return self._design_for(target)
