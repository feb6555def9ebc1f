"""Lifted (trial-domain) linear model of the closed loop, for norm-optimal ILC.

The nominal closed loop (arm plant, valves, camera sampling and latency, and
the paper's incremental PID) is linearised about a static equilibrium of the
reduced model using the *same* step functions the simulation uses, on the
same timeline (see :mod:`softarm_drake.timeline`). One physics
tick of plant + valve is linearised by central differences, composed into a
control-period map with the command switching at the controller's phase,
then closed with the PID. Its impulse responses give the block-Toeplitz
lifted matrix T, mapping the feedforward ff (N steps x 3 axes) to the
measured tip error (N x 3), time-major.

Everything is vectorised over a leading batch of tasks (knowledge-database
builds linearise thousands of targets at once).

The linearisation point is the configuration midway (in l and beta) between
start and target: the arm's stiffening makes the tangent gain at the target
up to ~2.4x the one at home, and the midpoint tangent is close to the secant
gain the learning actually sees.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from softarm_drake.arm import dynamics, statics
from softarm_drake.arm.params import ArmModel
from softarm_drake.controllers import quadrant
from softarm_drake.controllers.pid_ilc_law import pid_increment
from softarm_drake.controllers.settings import PidIlcParams
from softarm_drake.valves.proportional import ValveParams, bank

NZ = dynamics.NX + 5  # plant state + valve state


def _tick(m: ArmModel, vp: ValveParams, h: float, z, cmd):
    """Smooth (no dead zone / quantisation) plant + valve tick."""
    x = z[..., : dynamics.NX]
    v = z[..., dynamics.NX :]
    a = 1.0 - np.exp(-h / bank(vp).fill_s)  # each channel's filling lag
    return np.concatenate([dynamics.step(m, x, v, h), v + a * (cmd - v)], axis=-1)


def linearize_tick(m: ArmModel, vp: ValveParams, h: float, x_eq, p_eq):
    """Jacobians (A (B,19,19), Bu (B,19,5), C (B,3,19)) of one tick at rest."""
    m = dc.replace(m, hysteretic=False)
    x_eq = np.atleast_2d(x_eq)
    p_eq = np.atleast_2d(p_eq)
    batch = x_eq.shape[0]
    z_eq = np.concatenate([x_eq, p_eq], axis=-1)
    scale = np.array([1e-6] * 6 + [1e-2] * 5 + [1e-6] * 3 + [1e-2] * 5)
    eye = np.eye(NZ) * scale
    zp = z_eq[:, None, :] + eye[None]
    zm = z_eq[:, None, :] - eye[None]
    cmd = np.broadcast_to(p_eq[:, None, :], (batch, NZ, 5))
    a_mat = (_tick(m, vp, h, zp, cmd) - _tick(m, vp, h, zm, cmd)) / (2 * scale)[None, :, None]
    a_mat = np.swapaxes(a_mat, 1, 2)
    du = np.eye(5) * 1e-2
    zz = np.broadcast_to(z_eq[:, None, :], (batch, 5, NZ))
    b_mat = (
        _tick(m, vp, h, zz, p_eq[:, None, :] + du[None]) - _tick(m, vp, h, zz, p_eq[:, None, :] - du[None])
    ) / 2e-2
    b_mat = np.swapaxes(b_mat, 1, 2)
    xs = np.eye(dynamics.NX) * 1e-7
    tp = dynamics.tip_position(m, x_eq[:, None, :] + xs[None])
    tm = dynamics.tip_position(m, x_eq[:, None, :] - xs[None])
    c_plant = np.swapaxes((tp - tm) / 2e-7, 1, 2)
    c_mat = np.concatenate([c_plant, np.zeros((batch, 3, 5))], axis=-1)
    return a_mat, b_mat, c_mat


def linearization_point(m: ArmModel, start, target, bias: float = 0.0):
    """Rest state, chamber pressures and axis outputs midway (in l, beta)
    between start and target, for the actuation mode given by ``bias``."""
    l0, b0 = statics.config_for_tip(m, np.atleast_2d(start))
    l1, b1 = statics.config_for_tip(m, np.atleast_2d(target))
    tip_mid = statics.tip_for_config(m, 0.5 * (l0 + l1), 0.5 * (b0 + b1))
    axis = quadrant.static_axis_outputs(m, tip_mid, bias)
    pressures = quadrant.channels_from_axes(axis, np.atleast_2d(target), bias)
    return dynamics.equilibrium_state(m, pressures), pressures, axis


@dc.dataclass
class PeriodModel:
    """The station linearised over one control period (batched), command
    switching at the controller's phase: with z the plant + valve state and
    u the channel command held from the update, z⁺ = Φ z + Γ0 u_prev + Γ1 u
    (u_prev acts until the update, u after it); the tip deviation is C z.
    Axis outputs map to channels through ``selection`` (B, 5, 3)."""

    phi: np.ndarray  # (B, NZ, NZ)
    gamma0: np.ndarray  # (B, NZ, 5)
    gamma1: np.ndarray  # (B, NZ, 5)
    c: np.ndarray  # (B, 3, NZ)
    selection: np.ndarray  # (B, 5, 3)
    direction: np.ndarray  # (B, 3)
    x_eq: np.ndarray  # (B, NX) plant state at the linearisation point
    p_eq: np.ndarray  # (B, 5) channel pressures there
    axis_eq: np.ndarray  # (B, 3) axis outputs there


def drop_inert_states(a, b, c, x0_zero=True):
    """Remove the states a linear model can never move: x_i⁺ = x_i with no
    input (e.g. the Bouc-Wen hysteresis states when hysteresis is off, which
    linearise to poles at z = 1). Starting at 0 they stay 0, so dropping them
    is exact. Returns (a, b, c, kept indices)."""
    a, b, c = (np.asarray(v, dtype=float) for v in (a, b, c))
    n = a.shape[0]
    inert = [
        i
        for i in range(n)
        if abs(a[i, i] - 1.0) < 1e-12
        and np.all(np.abs(np.delete(a[i], i)) < 1e-12)
        and np.all(np.abs(b[i]) < 1e-12)
    ]
    keep = np.array([i for i in range(n) if i not in inert], dtype=int)
    return a[np.ix_(keep, keep)], b[keep], c[:, keep], keep


def period_model(m: ArmModel, vp: ValveParams, c: PidIlcParams, h: float, start, target) -> PeriodModel:
    """The control-period model at the midpoint linearisation (module docstring)."""
    target = np.atleast_2d(np.asarray(target, dtype=float))
    bias = c.antagonistic_bias_pa
    x_eq, p_eq, axis_eq = linearization_point(m, start, target, bias)
    a, b, cm = linearize_tick(m, vp, h, x_eq, p_eq)
    per = int(round(c.period_s / h))
    m0 = int(round(c.offset_s / h))
    eye = np.broadcast_to(np.eye(NZ), a.shape)
    # Command u_{k-1} acts on the first m0 ticks, u_k on the remaining ones.
    g_late = np.zeros_like(b)
    power = eye.copy()
    for _ in range(per - m0):
        g_late = g_late + power @ b
        power = power @ a
    a_late = power
    g_early = np.zeros_like(b)
    power = eye.copy()
    for _ in range(m0):
        g_early = g_early + power @ b
        power = power @ a
    a_early = power
    sel = quadrant.channel_jacobian(target, bias, axis_eq)
    direction, _, _ = quadrant.axis_layout(target, bias, c.pressure_limit_pa)
    return PeriodModel(
        phi=a_late @ a_early,
        gamma0=a_late @ g_early,
        gamma1=g_late,
        c=cm,
        selection=sel,
        direction=direction,
        x_eq=x_eq,
        p_eq=p_eq,
        axis_eq=axis_eq,
    )


def lifted_matrix(
    m: ArmModel,
    vp: ValveParams,
    c: PidIlcParams,
    h: float,
    start,
    target,
    n_steps: int,
) -> np.ndarray:
    """T (B, 3N, 3N): d(measured error) / d(feedforward), time-major."""
    target = np.atleast_2d(np.asarray(target, dtype=float))
    batch = target.shape[0]
    pm = period_model(m, vp, c, h, start, target)
    phi, gamma0, gamma1, cm, sel, direction = (pm.phi, pm.gamma0, pm.gamma1, pm.c, pm.selection, pm.direction)

    # Impulse responses, one per input axis, simulated in parallel: (B, 3, ...)
    z = np.zeros((batch, 3, NZ))
    u_prev = np.zeros((batch, 3, 5))
    fb = np.zeros((batch, 3, 3))
    integ = np.zeros((batch, 3, 3))
    eps_prev = np.full((batch, 3, 3), np.nan)  # no earlier error: Δε = 0 at the first step
    resp = np.zeros((batch, n_steps, 3, 3))  # [b, k, out_axis, in_axis]
    impulse = np.broadcast_to(np.eye(3), (batch, 3, 3))
    for k in range(n_steps):
        err = np.einsum("boz,biz->bio", cm, z)
        resp[:, k] = np.swapaxes(err, 1, 2)
        eps = -direction[:, None, :] * err
        p_comp, integ = pid_increment(c, eps, integ, eps_prev)
        fb = fb + p_comp
        axis_u = fb + (impulse if k == 0 else 0.0)
        u = np.einsum("bca,bia->bic", sel, axis_u)
        z = (
            np.einsum("bij,bkj->bki", phi, z)
            + np.einsum("bij,bkj->bki", gamma0, u_prev)
            + np.einsum("bij,bkj->bki", gamma1, u)
        )
        u_prev = u
        eps_prev = eps
    big = np.zeros((batch, 3 * n_steps, 3 * n_steps))
    for lag in range(n_steps):
        block = resp[:, lag]
        for j in range(n_steps - lag):
            k = j + lag
            big[:, 3 * k : 3 * k + 3, 3 * j : 3 * j + 3] = block
    return big


def q_gain(freq_hz, cutoff_hz: float, order: int):
    """|Q(f)|: the Butterworth gain 1 / sqrt(1 + (f / f_c)^(2 order)), squared
    (applied forwards and backwards: zero phase). 1 everywhere for f_c = 0."""
    f = np.asarray(freq_hz, dtype=float)
    if cutoff_hz <= 0:
        return np.ones_like(f)
    return 1.0 / (1.0 + (f / cutoff_hz) ** (2 * order))


def q_filter(n_steps: int, period_s: float, cutoff_hz: float, order: int) -> np.ndarray | None:
    """The robustness filter Q (N, N) on one axis of the learnt feedforward,
    or None for ``cutoff_hz`` = 0.

    Q = Cᵀ diag(|Q(f_k)|) C with C the orthonormal DCT-II of the trial
    (scipy.fft): basis k is a cosine of f_k = k / (2 N Ts) Hz. So Q is
    symmetric with eigenvalues |Q(f_k)| in (0, 1]: ‖Q‖₂ = 1, a constant passes
    exactly (k = 0) and, the cosine basis being the even extension of the
    trial, neither end is distorted (a causal or a padded ``filtfilt`` has
    neither property). The low-pass itself is the textbook ILC Q-filter."""
    if cutoff_hz <= 0:
        return None
    from scipy.fft import dct, idct

    freqs = np.arange(n_steps) / (2.0 * n_steps * period_s)
    basis = dct(np.eye(n_steps), type=2, norm="ortho", axis=0)  # C
    return idct(q_gain(freqs, cutoff_hz, order)[:, None] * basis, type=2, norm="ortho", axis=0)


@dc.dataclass
class LearningDesign:
    """Norm-optimal learning of a batch of tasks (see the law).

    The step is Δ = -K (we Tᵀ e + wr (ff - u_ref)) with K = (H + wu I)⁻¹,
    H = we TᵀT + wr I: the minimiser of the norm-optimal cost with prior.
    The law then filters the new memory with ``q`` (robustness, Q filter)."""

    lifted: np.ndarray  # (B, 3N, 3N) T
    inverse: np.ndarray  # (B, 3N, 3N) K
    we: float
    wr: float
    u_ref: np.ndarray  # (B, 3) static axis outputs at the target (the prior)
    contraction: np.ndarray  # (B,) 2-norm of the trial-to-trial operator (or its bound)
    q: np.ndarray | None = None  # (N, N) the Q filter per axis (None: none)
    gain: float = 1.0  # γ

    def filter(self, memory) -> np.ndarray:
        """Q on every axis of memories (B, N, 3) (unchanged without a Q filter):
        one GEMM over the whole batch (an einsum cost a knowledge build 15 %)."""
        if self.q is None:
            return memory
        batch, n_steps, _ = memory.shape
        flat = np.ascontiguousarray(memory.transpose(1, 0, 2)).reshape(n_steps, batch * 3)
        return (self.q @ flat).reshape(n_steps, batch, 3).transpose(1, 0, 2)

    def step(self, err, base) -> np.ndarray:
        """Δ (B, 3N) for errors (B, 3N) and feedforward ``base`` (B, 3N)."""
        prior = np.tile(self.u_ref, (1, err.shape[1] // 3))
        rhs = self.we * np.einsum("bji,bj->bi", self.lifted, err) + self.wr * (base - prior)
        return -np.einsum("bij,bj->bi", self.inverse, rhs)


def lifted_q(q: np.ndarray | None, n_steps: int) -> np.ndarray:
    """Q on the time-major lifted vector (3N, 3N): the same filter on each axis."""
    if q is None:
        return np.eye(3 * n_steps)
    return np.kron(q, np.eye(3))


def learning_operator(d: LearningDesign, lifted_true: np.ndarray) -> np.ndarray:
    """M (B, 3N, 3N): the trial-to-trial map of ff - ff* when the arm's
    lifted map is ``lifted_true`` while the law designs on ``d.lifted``:
    M = Q (I - γ K (we Tᵀ T_true + wr I)). ‖M‖₂ < 1 is monotonic
    convergence of the feedforward in the 2-norm on that arm."""
    n = d.lifted.shape[-1]
    h_true = d.we * (np.swapaxes(d.lifted, 1, 2) @ lifted_true) + d.wr * np.eye(n)[None]
    return lifted_q(d.q, n // 3)[None] @ (np.eye(n)[None] - d.gain * d.inverse @ h_true)


def axis_frequency_response(lifted: np.ndarray, axis: int, freqs_hz, period_s: float) -> np.ndarray:
    """P(f) (B, F) of one axis's diagonal block of a lifted map: the DTFT of
    its impulse response (the block's first column)."""
    h = lifted[:, axis::3, axis]  # (B, N): response at step k to an impulse at step 0
    k = np.arange(h.shape[1])
    w = 2 * np.pi * np.asarray(freqs_hz, dtype=float) * period_s
    return h @ np.exp(-1j * np.outer(k, w))


def tolerated_uncertainty(d: LearningDesign, c: PidIlcParams, freqs_hz) -> np.ndarray:
    """W(f) (B, 3, F): the multiplicative model error |Δ(f)| each axis's
    learning tolerates, frequency by frequency (``docs/control.md``).

    Per axis and frequency the update acts on the feedforward as
    Q (1 - b - c Δ) with D = we|P|² + wr + wu, b = γ (we|P|² + wr) / D and
    c = γ we|P|² / D, where P is the design model's response and
    P (1 + Δ) the arm's. |Q| |1 - b - c Δ| < 1 holds for every phase of Δ when
    |Δ| < W = (1/|Q| - (1 - b)) / c. Where the Q filter blocks (|Q| -> 0)
    W grows without bound: no model error there can make learning diverge."""
    wu = 1.0 / c.ilc.step_scale_pa**2
    qg = q_gain(freqs_hz, c.ilc.q_cutoff_hz, c.ilc.q_order)[None]
    out = []
    for axis in range(3):
        p2 = np.abs(axis_frequency_response(d.lifted, axis, freqs_hz, c.period_s)) ** 2
        den = d.we * p2 + d.wr + wu
        b = d.gain * (d.we * p2 + d.wr) / den
        cc = d.gain * d.we * p2 / den
        with np.errstate(divide="ignore"):
            out.append(np.where(cc > 0, (1.0 / qg - (1.0 - b)) / np.maximum(cc, 1e-300), np.inf))
    return np.stack(out, axis=1)


def norm_optimal_design(c: PidIlcParams, lifted: np.ndarray, u_ref: np.ndarray, exact_norm: bool = True):
    """Factor the norm-optimal step with prior for every task (batched).

    Without a Q filter the trial-to-trial operator on ff - ff* is I - γ K H, a
    function of H: its 2-norm is 1 - γ h_min / (h_min + wu) with h_min the
    least eigenvalue of H (>= wr). With the Q filter (‖Q‖₂ = 1) the operator
    is Q (I - γ K H), whose 2-norm is at most that; ``exact_norm`` computes
    it (an SVD per task), otherwise the bound with h_min = wr is reported
    (for large batches); it is what the exact value is whenever T has a
    nearly unobservable direction, as it does here (the last steps)."""
    we = 1.0 / c.ilc.error_scale_m**2
    wu = 1.0 / c.ilc.step_scale_pa**2
    wr = 1.0 / c.ilc.prior_scale_pa**2
    n = lifted.shape[-1]
    eye = np.eye(n)[None]
    hess = we * (np.swapaxes(lifted, 1, 2) @ lifted) + wr * eye
    inverse = np.linalg.inv(hess + wu * eye)
    q = q_filter(n // 3, c.period_s, c.ilc.q_cutoff_hz, int(c.ilc.q_order))
    d = LearningDesign(lifted, inverse, we, wr, u_ref, np.zeros(lifted.shape[0]), q, c.ilc.learning_gain)
    if exact_norm:
        d.contraction = np.linalg.norm(learning_operator(d, lifted), ord=2, axis=(1, 2))
    else:
        d.contraction = np.full(lifted.shape[0], 1.0 - c.ilc.learning_gain * wr / (wr + wu))
    return d


def design(m, vp, c, h, start, target, n_steps, exact_norm: bool = True) -> LearningDesign:
    """The norm-optimal learning design for the tasks (start, target)."""
    lifted = lifted_matrix(m, vp, c, h, start, target, n_steps)
    target = np.atleast_2d(np.asarray(target, dtype=float))
    u_ref = quadrant.static_axis_outputs(m, target, c.antagonistic_bias_pa)
    if c.feedforward == "static_map":
        u_ref = np.zeros_like(u_ref)  # the static map already supplies it
    return norm_optimal_design(c, lifted, u_ref, exact_norm)
