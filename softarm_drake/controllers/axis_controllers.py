"""The arm's alternative controllers (``docs/identification.md`` on the arm): per-axis PID
with filtered derivative, per-axis FOPID, or a MIMO MPC, behind the same
ports, watchdog and output stage as the PID + ILC controller, so a scenario
swaps them without touching the Diagram.

Per axis ζ in (x, y, z) and control period Ts the error is the PID + ILC
controller's ε = -dir · (ζ_meas - ζ_target) (> 0: more pressure), and

* ``pid`` / ``fopid``: the axis output is a discrete linear law of ε
  (:mod:`.lti`, Tustin at Ts) plus the optional static-map feedforward,
  clamped to the axis range with conditional integration;
* ``mpc``: one offset-free MPC (:mod:`.mpc`) for the three axis outputs on
  the station's control-period model linearised midway between start and
  target (:func:`.lifted_model.period_model`: plant, valves, command phase),
  in deviations from that point; constraints are the axis ranges and
  ``du_max``. The model state is reset at every trial to the re-homed
  station's deviation, the output disturbance absorbs the linearisation
  error.

Shared with PID + ILC (fields of the scenario's ``controller``): period,
phase, pressure limits, measurement timeout, DAC resolution (sigma-delta
rounding), static-map feedforward, antagonistic bias; the quadrant rule
and the vent-on-fault watchdog are the same functions.
"""

import dataclasses as dc
import time

import control as ct
import numpy as np
from pydrake.systems.framework import LeafSystem

from softarm_drake.arm import dynamics
from softarm_drake.controllers import fractional as fr
from softarm_drake.controllers import lifted_model, quadrant
from softarm_drake.controllers import output_stage as stage
from softarm_drake.controllers.lti import DiscreteLti, discretize, lti_update
from softarm_drake.controllers.mpc import CondensedMpc
from softarm_drake.controllers.settings import (
    AxisControllersConfig,
    FopidGains,
    PidIlcParams,
    validate_axis_controllers,
    validate_pid_ilc_params,
)


def axis_laws(kind: str, cfg: AxisControllersConfig, period_s: float) -> list[DiscreteLti]:
    """The three per-axis discrete laws of ``pid`` or ``fopid``."""
    laws = []
    for i in range(3):
        if kind == "pid":
            g = cfg.pid
            c = fr.pid_tf(g.kp[i], g.ki[i], g.kd[i], g.n_filter)
        else:
            f = cfg.fopid[i]
            c = fr.fopid_ss(FopidGains(f.kp, f.ki, f.kd, f.lam, f.mu), cfg.oustaloup)
        laws.append(discretize(ct.ss(c), period_s))
    return laws


@dc.dataclass
class ArmMpcDesign:
    """The MPC of one task (start, target): model in deviations."""

    mpc: CondensedMpc
    tip_eq: np.ndarray
    axis_eq: np.ndarray
    x_eq: np.ndarray
    p_eq: np.ndarray
    nz: int
    """Station states (plant + valves) before inert ones were dropped."""
    kept: np.ndarray
    """Indices of the station states the model keeps."""

    @property
    def n_model(self) -> int:
        """Model states: the kept station states, then the 3 previous inputs."""
        return len(self.kept) + 3


def arm_mpc_design(arm_model, valve_params, c: PidIlcParams, cfg: AxisControllersConfig, h, start, target):
    pm = lifted_model.period_model(arm_model, valve_params, c, h, start, target)
    phi, g0, g1, cm, sel = pm.phi[0], pm.gamma0[0], pm.gamma1[0], pm.c[0], pm.selection[0]
    nz = phi.shape[0]
    a = np.block([[phi, g0 @ sel], [np.zeros((3, nz)), np.zeros((3, 3))]])
    b = np.vstack([g1 @ sel, np.eye(3)])
    cc = np.hstack([cm, np.zeros((3, 3))])
    a, b, cc, keep = lifted_model.drop_inert_states(a, b, cc)
    tgt = np.atleast_2d(target)
    _, lo, hi = quadrant.axis_layout(tgt, stage.dac_bias(c, c.antagonistic_bias_pa), c.pressure_limit_pa)
    axis_eq = pm.axis_eq[0]
    mpc = CondensedMpc(a, b, cc, cfg.mpc, u_lo=lo[0] - axis_eq, u_hi=hi[0] - axis_eq)
    tip_eq = dynamics.tip_position(arm_model, pm.x_eq[0])
    return ArmMpcDesign(mpc, tip_eq, axis_eq, pm.x_eq[0], pm.p_eq[0], nz, keep[keep < nz])


class ArmAxisController(LeafSystem):
    """``pid``, ``fopid`` or ``mpc`` for the arm (module docstring), with the
    ports of :class:`~softarm_drake.controllers.pid_ilc.PidIlcController`.

    .. pydrake_system::

        name: ArmAxisController
        input_ports:
        - tip_measurement
        - tip_valid
        - tip_timestamp
        - target
        output_ports:
        - pressure_command
        - status

    State: ``feedback`` (the shared watchdog / output bookkeeping),
    ``law`` (the per-axis controller states, or the MPC model state and last
    input), ``records`` (this trial's errors and axis outputs per step).
    """

    def __init__(
        self,
        *,
        kind: str,
        params: PidIlcParams,
        config: AxisControllersConfig,
        trial_duration_s: float,
        arm_model,
        valve_params,
        time_step: float,
        start_m,
    ):
        super().__init__()
        if kind not in ("pid", "fopid", "mpc"):
            raise ValueError(f"ArmAxisController kind must be pid, fopid or mpc, got {kind!r}")
        validate_pid_ilc_params(params)
        validate_axis_controllers(config)
        self._kind = kind
        self._p = params
        self._cfg = config
        self._arm = arm_model
        self._valves = valve_params
        self._h = time_step if time_step > 0 else 0.025
        self._start = np.asarray(start_m, dtype=float).reshape(1, 3)
        self._n = stage.steps_per_trial(params, trial_duration_s)
        self._designs: dict = {}
        if kind == "mpc":
            self._laws = []
            # model state (station deviation, previous input), then the solver's warm start
            self._warm_at = lifted_model.NZ + 3
            n_law = self._warm_at + 3 * config.mpc.control_horizon * 3
        else:
            self._laws = axis_laws(kind, config, params.period_s)
            n_law = sum(lw.n for lw in self._laws)
        self._meas = self.DeclareVectorInputPort("tip_measurement", 3)
        self._valid = self.DeclareVectorInputPort("tip_valid", 1)
        self._stamp = self.DeclareVectorInputPort("tip_timestamp", 1)
        self._target = self.DeclareVectorInputPort("target", 3)
        self._fb = self.DeclareDiscreteState(stage.FeedbackState.initial(1).pack()[0])
        self._law_state = self.DeclareDiscreteState(np.zeros(max(n_law, 1)))
        self._rec = self.DeclareDiscreteState(np.full(self._n * 6, np.nan))
        # the wall time of each update's QP solve (MPC; NaN: none), a measurement no command uses
        self._solve = self.DeclareDiscreteState(np.full(max(self._n, 1), np.nan))
        self.DeclarePeriodicDiscreteUpdateEvent(params.period_s, params.offset_s, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._reset_trial)
        self.DeclareVectorOutputPort(
            "pressure_command", 5, self._calc_command, {self.discrete_state_ticket(self._fb)}
        )
        self.DeclareVectorOutputPort("status", 2, self._calc_status, {self.discrete_state_ticket(self._fb)})

    # --- the interface trials and summaries use --------------------------------
    @property
    def params(self) -> PidIlcParams:
        return self._p

    @property
    def kind(self) -> str:
        return self._kind

    @property
    def steps_per_trial(self) -> int:
        return self._n

    def feedback_state(self, context) -> stage.FeedbackState:
        return stage.FeedbackState.unpack(context.get_discrete_state(self._fb).get_value())

    def records(self, context) -> np.ndarray:
        return np.array(context.get_discrete_state(self._rec).get_value()).reshape(self._n, 6)

    def solve_times(self, context) -> np.ndarray:
        """The trial's QP solve times (s), one per solve (MPC; empty otherwise)."""
        v = np.array(context.get_discrete_state(self._solve).get_value())
        return v[np.isfinite(v)]

    def memory(self, context) -> np.ndarray:
        """No learning: an all-zero memory (the trial interface's shape)."""
        return np.zeros((self._n, 3))

    def set_memory(self, context, memory, learned: int = 1) -> None:
        raise ValueError(f"the {self._kind} controller has no learning memory to seed")

    def learning_report(self, context) -> None:
        """No learning, no supervisor."""
        return None

    def design_for(self, target) -> ArmMpcDesign:
        key = tuple(np.round(np.asarray(target, dtype=float), 9))
        if key not in self._designs:
            self._designs[key] = arm_mpc_design(
                self._arm, self._valves, self._p, self._cfg, self._h, self._start, np.array([key])
            )
        return self._designs[key]

    # --- events -------------------------------------------------------------------
    def _reset_trial(self, context, discrete_state):
        s = stage.FeedbackState.initial(1, context.get_time())
        target = self._target.Eval(context) if self._target.HasValue(context) else None
        if self._p.feedforward != "none" and target is not None:
            s.command = stage.initial_command(self._p, target, self._arm)
        discrete_state.get_mutable_vector(self._fb).SetFromVector(s.pack()[0])
        discrete_state.get_mutable_vector(self._rec).SetFromVector(np.full(self._n * 6, np.nan))
        discrete_state.get_mutable_vector(self._solve).SetFromVector(np.full(max(self._n, 1), np.nan))
        v = np.zeros(discrete_state.get_vector(self._law_state).size())
        if self._kind == "mpc" and target is not None and np.all(np.isfinite(target)):
            d = self.design_for(target)
            # the re-homed station, in deviations from the linearisation point
            bias = self._p.antagonistic_bias_pa
            p_home = quadrant.holding_pressures(self._arm, self._start, bias)[0]
            x_home = dynamics.equilibrium_state(self._arm, p_home)
            u0 = np.zeros(3)  # P_out,0 = 0, as the paper
            if self._p.feedforward == "static_map":
                u0 = quadrant.static_axis_outputs(self._arm, np.atleast_2d(target), bias)[0]
            nk = len(d.kept)
            v[:nk] = np.r_[x_home - d.x_eq, p_home - d.p_eq][d.kept]
            v[nk : nk + 3] = u0 - d.axis_eq  # the input before the first update
        discrete_state.get_mutable_vector(self._law_state).SetFromVector(v)

    def _update(self, context, discrete_state):
        p = self._p
        s = stage.FeedbackState.unpack(context.get_discrete_state(self._fb).get_value())
        meas = np.atleast_2d(self._meas.Eval(context))
        target = np.atleast_2d(self._target.Eval(context))
        valid = np.array([self._valid.Eval(context)[0] > 0.5])
        good, active, bad_target = stage.check_measurement(
            p.measurement_timeout_s, s, meas, valid, self._stamp.Eval(context), target, context.get_time()
        )
        safe_target = np.where(bad_target[:, None], 0.0, target)
        bias = stage.dac_bias(p, p.antagonistic_bias_pa)
        direction, lo, hi = quadrant.axis_layout(safe_target, bias, p.pressure_limit_pa)
        v = context.get_discrete_state(self._law_state).get_value().copy()
        records = self.records(context)
        k = int(s.k[0])
        err = meas - target
        solve = np.array(context.get_discrete_state(self._solve).get_value())
        if self._kind == "mpc":
            axis_out, solve_time = self._mpc_update(v, meas[0], safe_target[0], bool(active[0]), lo[0], hi[0])
            if 0 <= k < self._n:
                solve[k] = solve_time
        else:
            eps = (-direction * err)[0]
            ff = np.zeros(3)
            if p.feedforward == "static_map":
                ff = quadrant.static_axis_outputs(self._arm, safe_target, bias)[0]
            axis_out = np.zeros(3)
            i0 = 0
            for i, lw in enumerate(self._laws):
                xs = v[i0 : i0 + lw.n]
                if active[0]:
                    u, xs = lti_update(lw, xs, float(eps[i]), float(lo[0, i]), float(hi[0, i]), float(ff[i]))
                else:  # no new frame: hold the law's current output
                    u = float(np.clip((lw.c @ xs if lw.n else 0.0) + ff[i], lo[0, i], hi[0, i]))
                v[i0 : i0 + lw.n] = xs
                axis_out[i] = u
                i0 += lw.n
        sent = stage.emit_command(p, s, axis_out[None], lo, hi, safe_target, bias)
        if 0 <= k < self._n:
            records[k] = np.r_[np.where(good[0], err[0], np.nan), sent[0]]
        s.k = s.k + 1
        discrete_state.get_mutable_vector(self._fb).SetFromVector(s.pack()[0])
        discrete_state.get_mutable_vector(self._law_state).SetFromVector(v)
        discrete_state.get_mutable_vector(self._rec).SetFromVector(records.ravel())
        discrete_state.get_mutable_vector(self._solve).SetFromVector(solve)

    def _mpc_update(self, v, meas, target, active, lo, hi):
        """v = [station deviation z; previous input] (in place); returns the
        axis outputs and the solve's wall time (s; NaN: no solve)."""
        d = self.design_for(target)
        nk = len(d.kept)
        u_prev = v[nk : nk + 3].copy()
        if active:
            xi = v[: nk + 3]
            dist = (meas - d.tip_eq) - d.mpc.c @ xi
            t0 = time.perf_counter()
            warm = v[self._warm_at : self._warm_at + d.mpc.n_warm]
            du, v[self._warm_at : self._warm_at + d.mpc.n_warm] = d.mpc.solve_warm(
                xi, u_prev, target - d.tip_eq, dist, warm
            )
            solve_time = time.perf_counter() - t0
            u_new = np.clip(u_prev + du[:3], lo - d.axis_eq, hi - d.axis_eq)
        else:
            u_new, solve_time = u_prev, np.nan  # no new frame: hold
        v[: nk + 3] = d.mpc.a @ v[: nk + 3] + d.mpc.b @ u_new
        return d.axis_eq + u_new, solve_time

    def _calc_command(self, context, output):
        output.SetFromVector(
            context.get_discrete_state(self._fb).get_value()[stage.FeedbackState.slice_of("command")]
        )

    def _calc_status(self, context, output):
        x = context.get_discrete_state(self._fb).get_value()
        output.SetFromVector(
            [x[stage.FeedbackState.slice_of("vented").start], x[stage.FeedbackState.slice_of("reason").start]]
        )
