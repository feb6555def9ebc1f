"""The PID + iterative-learning controller as a Drake LeafSystem (``docs/control.md``)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from softarm_drake.arm.params import ArmModel
from softarm_drake.controllers import lifted_model
from softarm_drake.controllers import output_stage as stage
from softarm_drake.controllers import pid_ilc_law as law
from softarm_drake.controllers.settings import PidIlcParams, validate_pid_ilc_params
from softarm_drake.valves.proportional import ValveParams

_COMMAND = stage.FeedbackState.slice_of("command")
_VENTED = stage.FeedbackState.slice_of("vented")
_REASON = stage.FeedbackState.slice_of("reason")


class PidIlcController(LeafSystem):
    """Three axis controllers (x, y, z) with the quadrant rule, the paper's
    incremental PID and iterative learning (law and equations in
    :mod:`softarm_drake.controllers.pid_ilc_law`).

    State (all Drake discrete state, nothing global):

    * ``feedback``: per-trial PID state, watchdog and the current command;
    * ``records``: this trial's measured errors and axis outputs per step;
    * ``memory``: the learning memory carried from trial to trial;
    * ``learned``: how many trials the memory has learnt from.

    Every ``period_s`` at ``offset_s`` the controller updates from the latest
    camera frame. At the last step of a trial (``trial_duration_s``) it updates
    the memory. At initialisation (each ``Simulator.Initialize``, i.e. each
    trial) it clears ``feedback`` and ``records`` and keeps the memory.

    .. pydrake_system::

        name: PidIlcController
        input_ports:
        - tip_measurement
        - tip_valid
        - tip_timestamp
        - target
        output_ports:
        - pressure_command
        - status

    - ``tip_measurement`` (3, m), ``tip_valid`` (1), ``tip_timestamp`` (1, s):
      the camera's output.
    - ``target`` (3, m): desired tip position in frame A.
    - ``pressure_command`` (5, Pa): set-points for pea, b1, b2, b3, b4, within
      [0, pressure_limit_pa]; all 0 after a fault.
    - ``status`` (2): [vented (0/1), reason code] (codes in the law module).
    """

    def __init__(
        self,
        *,
        params: PidIlcParams,
        trial_duration_s: float,
        arm_model: ArmModel,
        valve_params: ValveParams,
        time_step: float,
        start_m,
    ):
        super().__init__()
        validate_pid_ilc_params(params)
        self._p = params
        self._n = stage.steps_per_trial(params, trial_duration_s)
        self._arm = arm_model
        self._valves = valve_params
        self._h = time_step if time_step > 0 else 0.025
        self._start = np.asarray(start_m, dtype=float).reshape(1, 3)
        self._designs: dict[tuple, lifted_model.LearningDesign] = {}
        self._meas = self.DeclareVectorInputPort("tip_measurement", 3)
        self._valid = self.DeclareVectorInputPort("tip_valid", 1)
        self._stamp = self.DeclareVectorInputPort("tip_timestamp", 1)
        self._target = self.DeclareVectorInputPort("target", 3)
        self._fb = self.DeclareDiscreteState(stage.FeedbackState.initial(1).pack()[0])
        self._rec = self.DeclareDiscreteState(np.full(self._n * 6, np.nan))
        self._mem = self.DeclareDiscreteState(np.zeros(self._n * 3))
        self._learned = self.DeclareDiscreteState(np.zeros(1))
        self.DeclarePeriodicDiscreteUpdateEvent(params.period_s, params.offset_s, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._reset_trial)
        self.DeclareVectorOutputPort(
            "pressure_command", 5, self._calc_command, {self.discrete_state_ticket(self._fb)}
        )
        self.DeclareVectorOutputPort("status", 2, self._calc_status, {self.discrete_state_ticket(self._fb)})

    @property
    def params(self) -> PidIlcParams:
        return self._p

    @property
    def steps_per_trial(self) -> int:
        return self._n

    def design_for(self, target) -> lifted_model.LearningDesign:
        """The norm-optimal design for ``target`` (cached: a pure function)."""
        key = tuple(np.round(np.asarray(target, dtype=float), 9))
        if key not in self._designs:
            self._designs[key] = lifted_model.design(
                self._arm, self._valves, self._p, self._h, self._start, np.array([key]), self._n
            )
        return self._designs[key]

    # --- state access -----------------------------------------------------
    def feedback_state(self, context) -> stage.FeedbackState:
        return stage.FeedbackState.unpack(context.get_discrete_state(self._fb).get_value())

    def records(self, context) -> np.ndarray:
        """(N, 6): measured error (3, NaN when no frame) and axis outputs (3)."""
        return np.array(context.get_discrete_state(self._rec).get_value()).reshape(self._n, 6)

    def memory(self, context) -> np.ndarray:
        """(N, 3): the learning memory per step and axis (Pa)."""
        return np.array(context.get_discrete_state(self._mem).get_value()).reshape(self._n, 3)

    def learned_trials(self, context) -> int:
        return int(context.get_discrete_state(self._learned).get_value()[0])

    def set_memory(self, context, memory, learned: int = 1) -> None:
        """Seed the learning memory (e.g. from the knowledge database)."""
        memory = np.asarray(memory, dtype=float)
        if memory.shape != (self._n, 3) or not np.all(np.isfinite(memory)):
            raise ValueError(f"memory must be {self._n} x 3 finite pressures")
        context.get_mutable_discrete_state(self._mem).SetFromVector(memory.ravel())
        context.get_mutable_discrete_state(self._learned).SetFromVector([float(learned)])

    # --- events -------------------------------------------------------------
    def _reset_trial(self, context, discrete_state):
        s = stage.FeedbackState.initial(1, context.get_time())
        if self._p.feedforward != "none" and self._target.HasValue(context):
            s.command = stage.initial_command(self._p, self._target.Eval(context), self._arm)
        discrete_state.get_mutable_vector(self._fb).SetFromVector(s.pack()[0])
        discrete_state.get_mutable_vector(self._rec).SetFromVector(np.full(self._n * 6, np.nan))

    def _update(self, context, discrete_state):
        s = stage.FeedbackState.unpack(context.get_discrete_state(self._fb).get_value())
        records = self.records(context)[None]
        memory = self.memory(context)[None]
        target = self._target.Eval(context)
        s, records = law.control_update(
            self._p,
            s,
            records,
            memory,
            self._meas.Eval(context),
            self._valid.Eval(context)[0] > 0.5,
            self._stamp.Eval(context)[0],
            target,
            context.get_time(),
            self._arm,
        )
        discrete_state.get_mutable_vector(self._fb).SetFromVector(s.pack()[0])
        discrete_state.get_mutable_vector(self._rec).SetFromVector(records.ravel())
        if int(s.k[0]) == self._n and self._p.ilc.law != "none":
            design = self.design_for(target) if self._p.ilc.law == "norm_optimal" else None
            learned = self.learned_trials(context)
            new = law.learning_update(
                self._p, records, memory, design, np.atleast_2d(target), np.array([learned])
            )
            discrete_state.get_mutable_vector(self._mem).SetFromVector(new.ravel())
            discrete_state.get_mutable_vector(self._learned).SetFromVector([learned + 1.0])

    def _calc_command(self, context, output):
        x = context.get_discrete_state(self._fb).get_value()
        output.SetFromVector(x[_COMMAND])

    def _calc_status(self, context, output):
        x = context.get_discrete_state(self._fb).get_value()
        output.SetFromVector([x[_VENTED.start], x[_REASON.start]])
