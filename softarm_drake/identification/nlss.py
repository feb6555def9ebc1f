"""Nonlinear state-space model trained on the simulation error
(``docs/identification.md``, "Nonlinear state space")::

    h(t)   = tanh(V [x(t); u(t)] + b)
    x(t+1) = A x(t) + B u(t) + W h(t)
    y(t)   = C x(t) + D u(t) + w h(t) + c

a linear state-space model (the best linear model) plus a one-hidden-layer
tanh network in the state and output equations, with ``nx`` states and
``nh`` hidden units. This is the structure of the neural and polynomial
nonlinear state-space models of the nonlinear-benchmark literature (PNLSS,
NLSS, SUBNET) in its smallest form: it represents the dynamic nonlinearities
a static input map cannot (a tank's square-root outflow, an overflow, a
chamber whose stiffness changes with its pressure).

Training is the standard one for these models: start from the linear
output-error model realised in state space with the network switched off
(W = 0, w = 0, so the start *is* the best linear model), then minimise the
squared simulation error over the estimation record (the initial state is a
parameter) by Levenberg–Marquardt (``scipy.optimize.least_squares``), from a
few seeded draws of V and b; the lowest estimation cost wins — the
validation record is never looked at. The network's weights are
regularised lightly towards zero (``ridge``) so that a unit that does not
help stays off.

Why this is written here: the libraries that train such models (deepSI,
SUBNET, torch-based) need PyTorch; sysidentpy's NARX is a one-step
(equation-error) model. What is hand-written is the simulation and its
exact Jacobian by forward sensitivities, compiled with numba; the test
compares that Jacobian with finite differences and, with the network off,
the simulation with ``scipy.signal.dlsim``.

On a record the model starts from an unknown state: :func:`initial_state`
fits it to the first few measured outputs (the benchmark protocol).
"""

import dataclasses as dc
import math

import numpy as np
from numba import njit
from scipy import optimize

#: LM iterations per start (each one simulation with its sensitivities)
MAX_ITERATIONS = 400
#: weight of the network's ridge penalty on the scaled signals' mean squared
#: error (chosen on the cascaded tanks' estimation record against 1e-4 and
#: 1e-1: docs/identification.md)
RIDGE = 1e-2
#: seeded starts of the hidden layer; the lowest estimation cost wins
STARTS = 8
#: starts per candidate of the order search (its winner gets all STARTS)
SEARCH_STARTS = 2


@dc.dataclass(frozen=True)
class Layout:
    """Where each block sits in the parameter vector."""

    nx: int
    nh: int

    @property
    def sizes(self) -> dict:
        nx, nh = self.nx, self.nh
        return {
            "A": nx * nx,
            "B": nx,
            "C": nx,
            "D": 1,
            "W": nx * nh,
            "w": nh,
            "V": nh * (nx + 1),
            "b": nh,
            "c": 1,
            "x0": nx,
        }

    @property
    def n(self) -> int:
        return sum(self.sizes.values())

    def slices(self) -> dict:
        out, at = {}, 0
        for k, n in self.sizes.items():
            out[k] = slice(at, at + n)
            at += n
        return out

    @property
    def network(self) -> np.ndarray:
        """Indices of the network's weights (W, w, V; what the ridge pulls to zero)."""
        s = self.slices()
        return np.r_[np.arange(s["W"].start, s["W"].stop), np.arange(s["w"].start, s["w"].stop)]


@njit(cache=True)
def _simulate(theta, u, nx, nh, x0, want_jacobian):
    """(y, dy/dθ) of the model (module docstring) from ``x0`` (``theta``'s own
    x0 block is ignored here; the Jacobian's x0 columns are the derivative
    with respect to ``x0``). The blocks sit in :class:`Layout`'s order."""
    p = theta.shape[0]
    o_a = 0
    o_b = o_a + nx * nx
    o_c = o_b + nx
    o_d = o_c + nx
    o_w = o_d + 1
    o_wy = o_w + nx * nh
    o_v = o_wy + nh
    o_bh = o_v + nh * (nx + 1)
    o_c0 = o_bh + nh
    o_x0 = o_c0 + 1
    a = theta[o_a:o_b].reshape(nx, nx)
    bb = theta[o_b:o_c]
    cc = theta[o_c:o_d]
    dd = theta[o_d]
    ww = theta[o_w:o_wy].reshape(nx, nh)
    wy = theta[o_wy:o_v]
    vv = theta[o_v:o_bh].reshape(nh, nx + 1)
    bh = theta[o_bh:o_c0]
    c0 = theta[o_c0]
    n = u.shape[0]
    y = np.empty(n)
    jac = np.zeros((n if want_jacobian else 1, p))
    x = x0.copy()
    s = np.zeros((nx, p))  # dx/dθ
    for r in range(nx):
        s[r, o_x0 + r] = 1.0
    z = np.empty(nx + 1)
    h = np.empty(nh)
    dh = np.zeros((nh, p))
    for k in range(n):
        for r in range(nx):
            z[r] = x[r]
        z[nx] = u[k]
        for j in range(nh):
            acc = bh[j]
            for l in range(nx + 1):
                acc += vv[j, l] * z[l]
            h[j] = math.tanh(acc)
        yk = dd * u[k] + c0
        for r in range(nx):
            yk += cc[r] * x[r]
        for j in range(nh):
            yk += wy[j] * h[j]
        y[k] = yk
        if want_jacobian:
            # dh = (1 - h²) (V_x s + direct)
            for j in range(nh):
                g = 1.0 - h[j] * h[j]
                for q in range(p):
                    acc = 0.0
                    for l in range(nx):
                        acc += vv[j, l] * s[l, q]
                    dh[j, q] = g * acc
                for l in range(nx + 1):
                    dh[j, o_v + j * (nx + 1) + l] += g * z[l]
                dh[j, o_bh + j] += g
            for q in range(p):
                acc = 0.0
                for r in range(nx):
                    acc += cc[r] * s[r, q]
                for j in range(nh):
                    acc += wy[j] * dh[j, q]
                jac[k, q] = acc
            for r in range(nx):
                jac[k, o_c + r] += x[r]
            jac[k, o_d] += u[k]
            for j in range(nh):
                jac[k, o_wy + j] += h[j]
            jac[k, o_c0] += 1.0
            s_new = np.zeros((nx, p))
            for r in range(nx):
                for q in range(p):
                    acc = 0.0
                    for l in range(nx):
                        acc += a[r, l] * s[l, q]
                    for j in range(nh):
                        acc += ww[r, j] * dh[j, q]
                    s_new[r, q] = acc
                for l in range(nx):
                    s_new[r, o_a + r * nx + l] += x[l]
                s_new[r, o_b + r] += u[k]
                for j in range(nh):
                    s_new[r, o_w + r * nh + j] += h[j]
            s = s_new
        x_new = np.empty(nx)
        for r in range(nx):
            acc = bb[r] * u[k]
            for l in range(nx):
                acc += a[r, l] * x[l]
            for j in range(nh):
                acc += ww[r, j] * h[j]
            x_new[r] = acc
        x = x_new
    return y, jac


def simulate(theta, layout: Layout, u, x0=None) -> np.ndarray:
    """The model's output on ``u`` (scaled units) from ``x0`` (default: θ's own)."""
    sl = layout.slices()
    x0 = theta[sl["x0"]] if x0 is None else np.asarray(x0, float)
    y, _ = _simulate(np.asarray(theta, float), np.asarray(u, float), layout.nx, layout.nh, x0, False)
    return y


def jacobian(theta, layout: Layout, u) -> np.ndarray:
    sl = layout.slices()
    _, jac = _simulate(
        np.asarray(theta, float), np.asarray(u, float), layout.nx, layout.nh, theta[sl["x0"]], True
    )
    return jac


@dc.dataclass
class Trained:
    layout: Layout
    theta: np.ndarray
    cost: float  # mean squared simulation error on the estimation record (scaled units)
    iterations: int
    converged: bool
    message: str
    start: str
    cost_per_start: dict


def linear_start(layout: Layout, a, b, c, d, level: float = 0.0) -> np.ndarray:
    """θ of the linear state-space model (A, B, C, D) with the network off."""
    sl = layout.slices()
    theta = np.zeros(layout.n)
    theta[sl["A"]] = np.asarray(a, float).ravel()
    theta[sl["B"]] = np.asarray(b, float).ravel()
    theta[sl["C"]] = np.asarray(c, float).ravel()
    theta[sl["D"]] = float(np.squeeze(d))
    theta[sl["c"]] = level
    return theta


def train(
    layout: Layout, u, y, theta_linear, *, starts: int = STARTS, seed: int = 0, max_iterations=MAX_ITERATIONS
):
    """Fit by simulation error from ``theta_linear`` with ``starts`` seeded
    draws of the hidden layer's input weights (module docstring)."""
    u, y = np.asarray(u, float), np.asarray(y, float)
    sl = layout.slices()
    net = layout.network
    n = len(y)
    scale = 1.0 / math.sqrt(n)
    ridge = math.sqrt(RIDGE)
    reg = np.zeros((net.size, layout.n))  # the ridge's rows of the Jacobian (constant)
    reg[np.arange(net.size), net] = ridge

    def fun(th):
        yh = simulate(th, layout, u)
        e = (yh - y) * scale
        if not np.all(np.isfinite(e)):
            return np.full(n + net.size, 1e3)
        return np.r_[e, ridge * th[net]]

    def jac(th):
        j = jacobian(th, layout, u) * scale
        if not np.all(np.isfinite(j)):
            j = np.nan_to_num(j, nan=0.0, posinf=0.0, neginf=0.0)
        return np.vstack([j, reg])

    theta_linear = np.asarray(theta_linear, float).copy()
    # the linear model's best initial state on this record, before the network learns
    theta_linear[sl["x0"]] = initial_state(theta_linear, layout, u, y, samples=min(n, 50))
    rng = np.random.default_rng(seed)
    results = {}
    for i in range(starts):
        th0 = theta_linear.copy()
        th0[sl["V"]] = rng.normal(0.0, 0.5, layout.nh * (layout.nx + 1))
        th0[sl["b"]] = rng.normal(0.0, 0.5, layout.nh)
        with np.errstate(all="ignore"):
            r = optimize.least_squares(
                fun, th0, jac=jac, method="lm", x_scale="jac", max_nfev=max_iterations, xtol=1e-10, ftol=1e-10
            )
        e = simulate(r.x, layout, u) - y
        cost = float(np.mean(e * e)) if np.all(np.isfinite(e)) else float("inf")
        results[f"seed {seed + i}"] = (cost, r)
    name = min(results, key=lambda k: results[k][0])
    cost, r = results[name]
    return Trained(
        layout=layout,
        theta=r.x,
        cost=cost,
        iterations=int(r.njev or 0),
        converged=bool(r.status > 0),
        message=str(r.message),
        start=name,
        cost_per_start={k: v[0] for k, v in results.items()},
    )


def initial_state(theta, layout: Layout, u, y, samples: int) -> np.ndarray:
    """The state at the record's first sample that best explains its first
    ``samples`` outputs (least squares; the minimum-norm one when they do
    not determine it)."""
    u, y = np.asarray(u, float)[:samples], np.asarray(y, float)[:samples]
    theta = np.asarray(theta, float)
    sl = layout.slices()
    x0 = np.zeros(layout.nx)

    def fun(x):
        return np.r_[simulate(theta, layout, u, x) - y, 1e-6 * x]

    def jac(x):
        _, j = _simulate(theta, u, layout.nx, layout.nh, x, True)
        return np.vstack([j[:, sl["x0"]], 1e-6 * np.eye(layout.nx)])

    best = None
    for start in (x0, theta[sl["x0"]]):
        with np.errstate(all="ignore"):
            r = optimize.least_squares(fun, start, jac=jac, method="lm", max_nfev=200)
        if best is None or r.cost < best.cost:
            best = r
    return best.x


def linearisation(theta, layout: Layout):
    """(A, B, C, D) of the model linearised at its equilibrium for u = 0
    (the estimation record's mean input)."""
    theta = np.asarray(theta, float)
    sl, nx, nh = layout.slices(), layout.nx, layout.nh
    a = theta[sl["A"]].reshape(nx, nx)
    b = theta[sl["B"]].reshape(nx, 1)
    c = theta[sl["C"]].reshape(1, nx)
    d = theta[sl["D"]].reshape(1, 1)
    ww = theta[sl["W"]].reshape(nx, nh)
    wy = theta[sl["w"]].reshape(1, nh)
    vv = theta[sl["V"]].reshape(nh, nx + 1)
    bh = theta[sl["b"]]

    def step(x):
        return a @ x + ww @ np.tanh(vv[:, :nx] @ x + bh) - x

    # (the equilibrium; where the solver cannot reach one, the point it got to,
    # which is where the record's mean input leaves the state)
    x = optimize.root(step, np.zeros(nx), method="hybr").x
    g = 1.0 - np.tanh(vv[:, :nx] @ x + bh) ** 2
    return (
        a + ww @ (g[:, None] * vv[:, :nx]),
        b + ww @ (g[:, None] * vv[:, nx:]),
        c + wy @ (g[:, None] * vv[:, :nx]),
        d + wy @ (g[:, None] * vv[:, nx:]),
    )
