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

#: the supervisor's state vector (``supervisor`` discrete state), by index
_S_GAIN, _S_ROLLBACKS, _S_FROZEN, _S_TRIALS, _S_BEST_TRIAL, _S_BEST_SCORE = range(6)
_S_BEST_AXIS = slice(6, 9)  # the least RMSE per axis so far (m)
_S_KIND, _S_AXIS, _S_BEFORE, _S_AFTER, _S_EVENT_TRIAL = range(9, 14)
_S_RMSE = slice(14, 17)  # the last trial's measured RMSE (m)
_S_CHATTER = slice(17, 20)  # the memory's alternation after the last update (Pa)
_S_SIZE = 20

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
    * ``learned``: how many trials the memory has learnt from;
    * ``supervisor`` and ``best_memory``: the learning supervisor's gain
      scale, rollbacks, frozen flag, best RMSE per axis, the best trial's
      memory and its last verdict (:meth:`learning_report`).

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
        sup0 = np.zeros(_S_SIZE)
        sup0[_S_GAIN], sup0[_S_BEST_SCORE], sup0[_S_BEST_AXIS] = 1.0, np.inf, np.inf
        self._sup = self.DeclareDiscreteState(sup0)
        self._best = self.DeclareDiscreteState(np.zeros(self._n * 3))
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
        context.get_mutable_discrete_state(self._best).SetFromVector(memory.ravel())

    def learning_report(self, context) -> dict:
        """The supervisor after the last trial: ``gain`` (the scale of the
        learning gain), ``rollbacks``, ``frozen``, the trial's measured
        RMSE and the memory's chatter, and ``event`` (one line, '' if the
        last update was accepted)."""
        x = np.array(context.get_discrete_state(self._sup).get_value())
        kind = int(x[_S_KIND])  # the cause of the last refused update
        frozen = x[_S_FROZEN] > 0  # a frozen supervisor refuses nothing more: its last event froze it
        event = ""
        if kind != law.LEARN_OK and int(x[_S_EVENT_TRIAL]) == int(x[_S_TRIALS]):
            axis = "xyz"[int(x[_S_AXIS])]
            if kind == law.LEARN_ROLLBACK_CHATTER:
                why = f"{axis} learnt input alternates {x[_S_AFTER] / 1e3:.2f} kPa RMS step to step"
            else:
                why = f"{axis} error rose {x[_S_BEFORE] * 1e3:.1f} -> {x[_S_AFTER] * 1e3:.1f} mm"
            event = (
                f"learning {'frozen' if frozen else 'rolled back'} at trial {int(x[_S_EVENT_TRIAL])}: {why}"
                f" (memory of trial {int(x[_S_BEST_TRIAL])}"
                + ("" if frozen else f", gain now x{x[_S_GAIN]:.2f}")
                + ")"
            )
        return {
            "gain_scale": float(x[_S_GAIN]),
            "rollbacks": int(x[_S_ROLLBACKS]),
            "frozen": bool(frozen),
            "best_trial": int(x[_S_BEST_TRIAL]),
            "measured_rmse_m": [float(v) for v in x[_S_RMSE]],
            "memory_chatter_pa": [float(v) for v in x[_S_CHATTER]],
            "event": event,
        }

    # --- events -------------------------------------------------------------
    def _reset_trial(self, context, discrete_state):
        s = stage.FeedbackState.initial(1, context.get_time())
        if self._p.feedforward != "none" and self._target.HasValue(context):
            s.command = stage.initial_command(self._p, self._target.Eval(context), self._arm)
        discrete_state.get_mutable_vector(self._fb).SetFromVector(s.pack()[0])
        discrete_state.get_mutable_vector(self._rec).SetFromVector(np.full(self._n * 6, np.nan))
        if self._p.ilc.law == "norm_optimal" and self._target.HasValue(context):
            self.design_for(self._target.Eval(context))  # now, not in the last control slot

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
            self._end_of_trial(context, discrete_state, records, memory, target)

    def _end_of_trial(self, context, discrete_state, records, memory, target) -> None:
        """The learning update, through the supervisor (class docstring)."""
        design = self.design_for(target) if self._p.ilc.law == "norm_optimal" else None
        learned = self.learned_trials(context)
        sup = np.array(context.get_discrete_state(self._sup).get_value())
        best = np.array(context.get_discrete_state(self._best).get_value()).reshape(1, self._n, 3)
        cfg = self._p.ilc.supervisor
        rmse = law.trial_rmse(records)[0]
        sup[_S_TRIALS] += 1
        trial = int(sup[_S_TRIALS])
        sup[_S_RMSE] = rmse

        def update():
            return law.learning_update(
                self._p, records, memory, design, np.atleast_2d(target), np.array([learned]), sup[_S_GAIN]
            )

        if not cfg.enabled:
            new = update()
        elif sup[_S_FROZEN] > 0:
            new = best
        else:
            best_axis = sup[_S_BEST_AXIS]
            excess = rmse - best_axis * (1.0 + cfg.rise_fraction)
            rise = (excess > 0) & (rmse - best_axis > cfg.rise_floor_m)
            new = None
            if np.any(rise):
                ratio = np.where(rise, rmse / np.maximum(best_axis, 1e-12), 0.0)
                axis = int(np.argmax(ratio))
                verdict, before, after = law.LEARN_ROLLBACK_RISE, best_axis[axis], rmse[axis]
            else:
                score = float(np.linalg.norm(rmse))
                calm = np.all(
                    law.chatter(memory)[0] <= cfg.chatter_limit_pa
                )  # a chattering memory is no best
                if score < sup[_S_BEST_SCORE] and calm:
                    sup[_S_BEST_SCORE], sup[_S_BEST_TRIAL] = score, trial
                    best = memory.copy()
                sup[_S_BEST_AXIS] = np.minimum(best_axis, rmse)
                candidate = update()
                alt = law.chatter(candidate)[0]
                if np.any(alt > cfg.chatter_limit_pa):
                    axis = int(np.argmax(alt))
                    verdict, before, after = law.LEARN_ROLLBACK_CHATTER, cfg.chatter_limit_pa, alt[axis]
                else:
                    new = candidate
            if new is None:  # roll back to the best trial's memory, learn slower (or not at all)
                new = best
                sup[_S_ROLLBACKS] += 1
                sup[_S_GAIN] *= cfg.gain_factor
                if sup[_S_ROLLBACKS] > cfg.max_rollbacks:
                    sup[_S_FROZEN] = 1.0
                sup[_S_KIND], sup[_S_AXIS], sup[_S_BEFORE], sup[_S_AFTER] = verdict, axis, before, after
                sup[_S_EVENT_TRIAL] = trial
        sup[_S_CHATTER] = law.chatter(new)[0]
        discrete_state.get_mutable_vector(self._mem).SetFromVector(new.ravel())
        discrete_state.get_mutable_vector(self._learned).SetFromVector([learned + 1.0])
        discrete_state.get_mutable_vector(self._sup).SetFromVector(sup)
        discrete_state.get_mutable_vector(self._best).SetFromVector(best.ravel())

    def _calc_command(self, context, output):
        x = context.get_discrete_state(self._fb).get_value()
        output.SetFromVector(x[_COMMAND])

    def _calc_status(self, context, output):
        x = context.get_discrete_state(self._fb).get_value()
        output.SetFromVector([x[_VENTED.start], x[_REASON.start]])
