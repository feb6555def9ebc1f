"""Linear MPC (``docs/identification.md``): condensed QP solved by OSQP with warm start, and
its Drake LeafSystem.

Model (discrete, strictly proper): x⁺ = A x + B u, y = C x. A plant with
direct feedthrough (y = C x + D u, e.g. the paper's biproper G(s)) is made
strictly proper by :func:`strictly_proper`: what the controller measures at
an update is the output *before* its new command acts, y_k = C x_k + D
u_{k-1}, i.e. the state [x; u_{k-1}].

At each update, with the model state x̂ (propagated with the applied
commands) and the output disturbance d = y_meas - C x̂ (offset-free, as in
DMC), the moves ΔU = (Δu_0 .. Δu_{m-1}) minimise

    Σ_{i=1..p} ‖ŷ_{k+i} + d - r‖²_Q  +  Σ_{j<m} ‖Δu_j‖²_R

with u_{k+j} = u_{k-1} + Σ_{l<=j} Δu_l, held after the control horizon m,
subject to u_min <= u <= u_max and |Δu| <= Δu_max. Condensed, the QP has
m·nu variables and 2·m·nu constraint rows; its Hessian is constant, so OSQP
is set up once and every update changes only q, l and u (warm started from
the previous solution). Variables are scaled by the input range so OSQP's
tolerances mean the same thing for pascals and for unit-less inputs.
"""

import numpy as np
import osqp
from pydrake.systems.framework import BasicVector, LeafSystem
from scipy import sparse

from softarm_drake.controllers.settings import MpcParams, validate_mpc


def strictly_proper(a, b, c, d):
    """(A, B, C) of [x; u_{k-1}] for a model with feedthrough D (see module)."""
    a, b, c, d = (np.atleast_2d(np.asarray(v, dtype=float)) for v in (a, b, c, d))
    if not np.any(d):
        return a, b, c
    n, nu = b.shape
    a2 = np.block([[a, np.zeros((n, nu))], [np.zeros((nu, n)), np.zeros((nu, nu))]])
    b2 = np.vstack([b, np.eye(nu)])
    c2 = np.hstack([c, d])
    return a2, b2, c2


class CondensedMpc:
    """The QP of the module docstring for a fixed model, solved with OSQP.

    ``u_lo`` / ``u_hi`` (nu) override the scalar ``params.u_min`` /
    ``u_max`` per input (e.g. the arm's three axis ranges)."""

    def __init__(self, a, b, c, params: MpcParams, *, u_lo=None, u_hi=None, eps: float = 1e-7):
        validate_mpc(params)
        self.a, self.b, self.c = (np.atleast_2d(np.asarray(v, dtype=float)) for v in (a, b, c))
        n, nu = self.b.shape
        ny = self.c.shape[0]
        if self.a.shape != (n, n) or self.c.shape[1] != n:
            raise ValueError("MPC model matrices have inconsistent shapes")
        self.p, self.m = int(params.prediction_horizon), int(params.control_horizon)
        self.params = params
        self.nu, self.ny = nu, ny
        self.u_lo = np.broadcast_to(
            np.asarray(params.u_min if u_lo is None else u_lo, dtype=float), (nu,)
        ).copy()
        self.u_hi = np.broadcast_to(
            np.asarray(params.u_max if u_hi is None else u_hi, dtype=float), (nu,)
        ).copy()
        if np.any(self.u_lo >= self.u_hi):
            raise ValueError(f"MPC input bounds must satisfy u_lo < u_hi, got {self.u_lo} .. {self.u_hi}")
        p, m = self.p, self.m
        # Predictions Y = Psi x + Gu u_prev + Theta dU (stacked y_{k+1..k+p}).
        psi = np.zeros((p * ny, n))
        steps = np.zeros((p + 1, ny, nu))  # S_i = sum_{j<i} C A^j B
        power = np.eye(n)
        for i in range(1, p + 1):
            steps[i] = steps[i - 1] + self.c @ power @ self.b
            power = self.a @ power
            psi[(i - 1) * ny : i * ny] = self.c @ power
        theta = np.zeros((p * ny, m * nu))
        for i in range(1, p + 1):
            for j in range(min(i, m)):
                theta[(i - 1) * ny : i * ny, j * nu : (j + 1) * nu] = steps[i - j]
        self.psi, self.gu, self.theta = psi, np.vstack([steps[i] for i in range(1, p + 1)]), theta
        # Decision variables z = ΔU / scale (per input: its range, else 1).
        span = self.u_hi - self.u_lo
        self.scale_u = np.where(np.isfinite(span), span, 1.0)
        self._scale = np.tile(self.scale_u, m)
        th = theta * self._scale
        self._th_q = params.output_weight * th.T
        hess = 2 * (params.output_weight * th.T @ th + params.move_weight * np.diag(self._scale**2))
        self.hessian = hess
        lower_tri = np.kron(np.tril(np.ones((m, m))), np.eye(nu))
        self._cum = lower_tri
        a_con = np.vstack([lower_tri * self._scale, np.eye(m * nu)])  # u bounds (Pa) ; z bounds
        self._solver = osqp.OSQP()
        big = 1e20
        self._solver.setup(
            P=sparse.triu(sparse.csc_matrix(hess), format="csc"),
            q=np.zeros(m * nu),
            A=sparse.csc_matrix(a_con),
            l=np.full(2 * m * nu, -big),
            u=np.full(2 * m * nu, big),
            warm_starting=True,
            verbose=False,
            eps_abs=eps,
            eps_rel=eps,
            polishing=False,
            max_iter=4000,
        )
        self.last_status = ""
        k = m * nu
        self._rep_y = np.tile(np.eye(ny), (p, 1))
        self._rep_u = np.tile(np.eye(nu), (m, 1))
        self._q_mat = 2 * self._th_q
        du = np.minimum(params.du_max / self._scale, 1e20)
        self._lo = np.r_[np.zeros(k), -du]
        self._hi = np.r_[np.zeros(k), du]
        self._u_lo_rep = np.tile(self.u_lo, m)
        self._u_hi_rep = np.tile(self.u_hi, m)
        # osqp 1.x's Python wrapper spends ~80 µs per update + solve building
        # namespaces (5x the solve itself); at 1 kHz we call its compiled
        # extension object directly when it is there (pinned osqp 1.1.3),
        # and fall back to the public API otherwise.
        ext = getattr(self._solver, "_solver", None)
        self._ext = (
            ext if all(hasattr(ext, k) for k in ("update_data_vec", "solve", "solution", "info")) else None
        )

    def solve(self, x, u_prev, r, d) -> np.ndarray:
        """ΔU (m·nu) for model state ``x``, previous input ``u_prev`` (nu),
        reference ``r`` (ny) and output disturbance ``d`` (ny).

        Written for speed (it runs at 1 kHz): preallocated bounds, matrix
        products instead of tiling."""
        u_prev = np.asarray(u_prev, dtype=float).reshape(self.nu)
        off = (np.asarray(d, dtype=float) - np.asarray(r, dtype=float)).reshape(self.ny)
        free = self.psi @ np.asarray(x, dtype=float) + self.gu @ u_prev + self._rep_y @ off
        u_rep = self._rep_u @ u_prev
        lo, hi, k = self._lo, self._hi, self.m * self.nu
        np.clip(self._u_lo_rep - u_rep, -1e20, 1e20, out=lo[:k])
        np.clip(self._u_hi_rep - u_rep, -1e20, 1e20, out=hi[:k])
        q = self._q_mat @ free
        if self._ext is not None:
            self._ext.update_data_vec(q=q, l=lo, u=hi)
            self._ext.solve()
            self.last_status = self._ext.info.status
            self._solution = self._ext.solution
            sol = self._solution.x
        else:
            self._solver.update(q=q, l=lo, u=hi)
            res = self._solver.solve(raise_error=False)
            self.last_status = res.info.status
            self._solution = res
            sol = res.x
        if sol is None or not np.all(np.isfinite(sol)):
            return np.zeros(k)
        return sol * self._scale

    @property
    def n_warm(self) -> int:
        """Size of a warm start: the primal (m nu) and dual (2 m nu) iterates."""
        return 3 * self.m * self.nu

    def solve_warm(self, x, u_prev, r, d, warm) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`solve` warm-started from ``warm`` (the primal and dual
        iterates of the previous solve, kept by the caller in its Context),
        returning (ΔU, the new warm start). The result is then a function of
        the arguments alone, never of this object's history: two runs of one
        Diagram, or two contexts, give identical commands (tested)."""
        k = self.m * self.nu
        warm = np.asarray(warm, dtype=float)
        target = self._ext if self._ext is not None else self._solver
        target.warm_start(x=warm[:k], y=warm[k:])
        du = self.solve(x, u_prev, r, d)
        new = np.r_[np.asarray(self._solution.x, dtype=float), np.asarray(self._solution.y, dtype=float)]
        return du, np.where(np.isfinite(new), new, 0.0)


class MpcController(LeafSystem):
    """Offset-free linear MPC (see the module docstring) for one loop.

    .. pydrake_system::

        name: MpcController
        input_ports:
        - reference
        - measurement
        output_ports:
        - command

    - ``reference`` (ny), ``measurement`` (ny): r and the measured y.
    - ``command`` (nu): u, held between updates (every ``dt`` s from t = 0).

    - ``solve_time`` (1, s): the wall time of the last QP solve (NaN
      before the first and when no solve ran); :func:`log_solve_times`
      logs it at every update.

    State: [model state x̂ (n), last command (nu), the solver's warm start
    (primal and dual iterates), the last solve time]: every solve starts
    from the Context, so a run repeats exactly, whatever ran before it (the
    solve time is a measurement that no command depends on).
    """

    def __init__(self, *, a, b, c, dt: float, params: MpcParams, x0=None, u_initial=None):
        super().__init__()
        self._mpc = CondensedMpc(a, b, c, params)
        n, nu, ny = self._mpc.a.shape[0], self._mpc.nu, self._mpc.ny
        self._n, self._nu = n, nu
        self._r = self.DeclareVectorInputPort("reference", ny)
        self._y = self.DeclareVectorInputPort("measurement", ny)
        init = np.zeros(n + nu + self._mpc.n_warm + 1)
        if x0 is not None:
            init[:n] = x0
        if u_initial is not None:
            init[n : n + nu] = u_initial
        init[-1] = np.nan
        self._state = self.DeclareDiscreteState(init)
        self.period_s = float(dt)
        self.DeclarePeriodicDiscreteUpdateEvent(dt, 0.0, self._update)
        deps = {self.discrete_state_ticket(self._state)}
        self.DeclareVectorOutputPort("command", BasicVector(nu), self._calc, deps)
        self.DeclareVectorOutputPort(
            "solve_time",
            1,
            lambda c, o: o.SetAtIndex(0, c.get_discrete_state(self._state).get_value()[-1]),
            deps,
        )

    @property
    def mpc(self) -> CondensedMpc:
        return self._mpc

    def _update(self, context, discrete_state):
        import time

        v = context.get_discrete_state(self._state).get_value()
        x, u_prev = v[: self._n], v[self._n : self._n + self._nu]
        warm = v[self._n + self._nu : -1].copy()
        y = self._y.Eval(context)
        r = self._r.Eval(context)
        mpc = self._mpc
        solve_time = np.nan
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(r))):
            u = np.clip(np.zeros(self._nu), mpc.u_lo, mpc.u_hi)  # safe: vent
        else:
            d = y - mpc.c @ x
            t0 = time.perf_counter()
            du, warm = mpc.solve_warm(x, u_prev, r, d, warm)
            solve_time = time.perf_counter() - t0
            u = np.clip(u_prev + du[: self._nu], mpc.u_lo, mpc.u_hi)
        x_next = mpc.a @ x + mpc.b @ u
        discrete_state.get_mutable_vector(self._state).SetFromVector(np.r_[x_next, u, warm, solve_time])

    def _calc_solve_time(self, context, output):
        output.SetAtIndex(0, context.get_discrete_state(self._state).get_value()[-1])

    def _calc(self, context, output):
        output.SetFromVector(
            context.get_discrete_state(self._state).get_value()[self._n : self._n + self._nu]
        )


def log_solve_times(builder, controller):
    """A ``VectorLogSink`` of ``controller``'s ``solve_time`` output at
    every update (its ``period_s``), or None for a controller without one."""
    if not controller.HasOutputPort("solve_time"):
        return None
    from pydrake.systems.primitives import VectorLogSink

    sink = builder.AddNamedSystem("log_solve_time", VectorLogSink(1, controller.period_s))
    builder.Connect(controller.GetOutputPort("solve_time"), sink.get_input_port())
    return sink


def logged_solve_times(sink, root_context) -> list[float]:
    """The solve times (s) a :func:`log_solve_times` sink holds (every solve once)."""
    if sink is None:
        return []
    log = sink.GetLog(sink.GetMyContextFromRoot(root_context)).data()[0]
    return [float(v) for v in log[np.isfinite(log)]]


def reference_first_move(a, b, c, params: MpcParams, x, u_prev, r, d) -> np.ndarray:
    """Δu_0 from an independent formulation (tests): the *uncondensed* QP
    over states and inputs, built with Drake's MathematicalProgram and solved
    by Clarabel (an interior-point solver, not OSQP)."""
    from pydrake.solvers import ClarabelSolver, MathematicalProgram

    a, b, c = (np.atleast_2d(np.asarray(v, dtype=float)) for v in (a, b, c))
    n, nu = b.shape
    p, m = params.prediction_horizon, params.control_horizon
    prog = MathematicalProgram()
    xs = prog.NewContinuousVariables(p + 1, n, "x")
    us = prog.NewContinuousVariables(p, nu, "u")
    prog.AddLinearEqualityConstraint(np.eye(n), np.asarray(x, dtype=float), xs[0])
    for i in range(p):
        # x_{i+1} = A x_i + B u_i
        prog.AddLinearEqualityConstraint(
            np.hstack([np.eye(n), -a, -b]), np.zeros(n), np.r_[xs[i + 1], xs[i], us[i]]
        )
        if i >= m:
            prog.AddLinearEqualityConstraint(
                np.hstack([np.eye(nu), -np.eye(nu)]), np.zeros(nu), np.r_[us[i], us[i - 1]]
            )
        prev = np.atleast_1d(u_prev) if i == 0 else None
        for j in range(nu):
            prog.AddBoundingBoxConstraint(params.u_min, params.u_max, us[i, j])
            if i < m:
                if i == 0:
                    prog.AddBoundingBoxConstraint(prev[j] - params.du_max, prev[j] + params.du_max, us[0, j])
                else:
                    prog.AddLinearConstraint(
                        np.array([[1.0, -1.0]]),
                        [-params.du_max],
                        [params.du_max],
                        np.r_[us[i, j], us[i - 1, j]],
                    )
    for i in range(1, p + 1):
        # (C x_i + d - r)' Q (C x_i + d - r)
        q = params.output_weight
        off = np.asarray(d, dtype=float) - np.asarray(r, dtype=float)
        prog.AddQuadraticCost(2 * q * c.T @ c, 2 * q * c.T @ off, q * float(off @ off), xs[i], is_convex=True)
    for i in range(m):
        w = params.move_weight
        if i == 0:
            up = np.atleast_1d(np.asarray(u_prev, dtype=float))
            prog.AddQuadraticCost(2 * w * np.eye(nu), -2 * w * up, w * float(up @ up), us[0])
        else:
            k = np.hstack([np.eye(nu), -np.eye(nu)])
            prog.AddQuadraticCost(2 * w * k.T @ k, np.zeros(2 * nu), np.r_[us[i], us[i - 1]], is_convex=True)
    result = ClarabelSolver().Solve(prog)
    if not result.is_success():
        raise RuntimeError(f"reference MPC QP failed: {result.get_solution_result()}")
    return result.GetSolution(us[0]) - np.atleast_1d(u_prev)
