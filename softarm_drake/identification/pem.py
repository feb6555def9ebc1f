"""Prediction-error estimation of the general polynomial model
(``docs/identification.md``)::

    A(q) y(t) = B(q)/F(q) x(t) + C(q)/D(q) e(t),   x = u, or x = f(u) (Hammerstein)

with B starting at q^-nk. ARMAX (nd = nf = 0), OE (na = nc = nd = 0) and BJ
(na = 0) are special cases. The parameters minimise the sum of squared
one-step prediction errors ε = (D/C)(A y − (B/F) x), MATLAB's ``pem``.

Why this is written here and not taken from a library: ``sippy-unipi``'s OE
and BJ (CasADi + IPOPT from a zero start) collapse on over-specified orders
(F → 1) and return wrong noise models, and no maintained Python package
offers a prediction-error method with the standard initialisation. What is
used from libraries: ``scipy.signal.lfilter`` for every filter and
``scipy.optimize.least_squares`` (Levenberg–Marquardt, MINPACK) for the
iterations. The method is the textbook one [Ljung, *System Identification*,
2nd ed., ch. 7 and 10]:

* **Initialisation** as the standard tools do: the plant B/F by
  instrumental variables (simplified refined IV, instruments from the
  current model's simulated output, all signals pre-filtered by 1/F), the
  noise model C/D by Hannan–Rissanen on the output residual (a long AR
  model gives the innovations, then one least-squares fit of the ARMA).
  ARMAX starts from the same long-AR innovations.
* **Stability by construction**: F, C and D are parametrised by their
  reflection coefficients (:mod:`.polynomials`), so every iterate has a
  stable plant, a stable noise model and an invertible predictor.
* **Initial conditions and the output offset** are estimated (as MATLAB's
  ``InitialCondition: estimate``): the unknown prehistory enters the errors
  as impulse responses P/(CF/D) and Q/C with short polynomials P, Q, linear
  in their coefficients, and a constant μ is subtracted from the output
  (centring by the record's means leaves one: a record that starts away
  from its steady state has a mean that is not G(1) times the input's, and
  an unmodelled constant drags D's root towards 1).
* **Analytic Jacobian** of ε from filtered, shifted signals; the chain rule
  through the reflection parametrisation by complex-step differentiation of
  that (tiny) map.
* **Deterministic restarts**: IV + Hannan–Rissanen; a long ARX model's
  plant reduced to the model's orders; OE first, then the noise model of its
  residual; a white-noise start; least-squares ARX for OE. The lowest cost
  wins.

Everything here works on centred and scaled signals (:func:`fit`); the
caller converts back to physical units.
"""

import dataclasses as dc

import numpy as np
from scipy import linalg, optimize, signal

from softarm_drake.identification import polynomials as poly

KEYS = ("na", "nb", "nc", "nd", "nf", "nk")


@dc.dataclass(frozen=True)
class Structure:
    """Orders of the general model; ``segments`` > 0 adds a piecewise-linear
    input nonlinearity with that many segments (Hammerstein)."""

    na: int = 0
    nb: int = 1
    nc: int = 0
    nd: int = 0
    nf: int = 0
    nk: int = 1
    segments: int = 0

    @classmethod
    def of(cls, orders: dict) -> "Structure":
        return cls(**{k: int(v) for k, v in orders.items() if k in (*KEYS, "segments")})

    @property
    def n_model(self) -> int:
        """Free model parameters (what AIC/BIC count; the Hammerstein map's
        scale is fixed by the linear block's unit static gain)."""
        # a Hammerstein map adds segments + 1 values and takes one B coefficient
        return self.na + self.nb + self.nc + self.nd + self.nf + self.segments

    @property
    def n_p(self) -> int:
        """Initial-condition coefficients behind 1/F (0 without F)."""
        return max(self.nf, self.nb + self.nk - 1) if self.nf else 0

    @property
    def n_q(self) -> int:
        """Initial-condition coefficients behind 1/C."""
        n = max(self.na + self.nd, self.nc, self.nd)
        if not self.nf:
            n = max(n, self.nb + self.nk - 1 + self.nd)
        return n


@dc.dataclass
class Polys:
    """One model's polynomials (ascending powers of q⁻¹; monic except B,
    which holds its nb coefficients from q^-nk on) and the input map."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    f: np.ndarray
    nk: int
    knots: np.ndarray | None = None  # Hammerstein: x = interp(u, knots, values)
    values: np.ndarray | None = None

    @property
    def b_full(self) -> np.ndarray:
        return np.r_[np.zeros(self.nk), self.b]

    def input(self, u) -> np.ndarray:
        if self.knots is None:
            return np.asarray(u, float)
        return hat_basis(u, self.knots) @ self.values


@dc.dataclass
class Fit:
    polys: Polys
    cost: float  # mean squared one-step prediction error (scaled units)
    converged: bool
    iterations: int  # Jacobian evaluations (LM iterations)
    evaluations: int
    message: str
    restart: str  # which start won
    cost_per_restart: dict
    covariance: dict = dc.field(default_factory=dict)  # the winner's, per block (a, b, c, d, f): λ (JᵀJ)⁻¹


def hat_basis(u, knots) -> np.ndarray:
    """Piecewise-linear interpolation basis (N × len(knots)), extrapolating
    the end segments linearly: f(u) = basis(u) @ values."""
    u = np.asarray(u, float)
    k = np.asarray(knots, float)
    seg = np.clip(np.searchsorted(k, u, side="right") - 1, 0, len(k) - 2)
    t = (u - k[seg]) / (k[seg + 1] - k[seg])
    out = np.zeros((len(u), len(k)))
    rows = np.arange(len(u))
    out[rows, seg] = 1.0 - t
    out[rows, seg + 1] = t
    return out


# --- the predictor and its Jacobian -------------------------------------------------
class Predictor:
    """Prediction errors of one :class:`Structure` on (u, y), as a function
    of the unconstrained parameter vector θ (see module docstring)."""

    def __init__(self, s: Structure, u, y, knots=None):
        self.s = s
        self.u = np.asarray(u, float)
        self.y = np.asarray(y, float)
        self.n = len(y)
        self.delta = np.zeros(self.n)
        self.delta[0] = 1.0
        self.knots = None if not s.segments else np.asarray(knots, float)
        self.phi = None if self.knots is None else hat_basis(self.u, self.knots)
        nb_free = s.nb - 1 if s.segments else s.nb
        sizes = {
            "a": s.na,
            "b": nb_free,
            "c": s.nc,
            "d": s.nd,
            "f": s.nf,
            "g": s.segments + 1 if s.segments else 0,
            "p": s.n_p,
            "q": s.n_q,
            "m": 1,
        }
        self.theta_slices = _slices(sizes)
        raw_sizes = dict(sizes, b=s.nb)
        self.raw_slices = _slices(raw_sizes)
        self.n_theta = sum(sizes.values())
        self.n_raw = sum(raw_sizes.values())

    # θ <-> raw coefficients
    def raw(self, theta) -> np.ndarray:
        """Raw coefficients [a, b, c, d, f, g, p, q] (complex θ allowed)."""
        sl, s = self.theta_slices, self.s
        parts = {}
        for key in ("c", "d", "f"):
            th = theta[sl[key]]
            parts[key] = poly.step_up(np.tanh(th))[1:] if th.size else th
        b = theta[sl["b"]]
        if s.segments:  # unit static gain: B(1) = F(1) (the map f is the static map)
            b = np.r_[b, 1.0 + np.sum(parts["f"]) - np.sum(b)]
        out = [theta[sl["a"]], b, parts["c"], parts["d"], parts["f"], theta[sl["g"]]]
        out += [theta[sl["p"]], theta[sl["q"]], theta[sl["m"]]]
        return np.concatenate(out)

    def theta_of(self, pol: Polys, p=None, q=None) -> np.ndarray:
        s = self.s
        a = np.r_[pol.a, np.zeros(max(0, s.na + 1 - len(pol.a)))][: s.na + 1]
        th = [a[1:], pol.b[:-1] if s.segments else pol.b]
        for arr, order in ((pol.c, s.nc), (pol.d, s.nd), (pol.f, s.nf)):
            arr = np.r_[arr, np.zeros(max(0, order + 1 - len(arr)))][: order + 1]
            th.append(poly.to_theta(arr) if order else np.zeros(0))
        th.append(pol.values if s.segments else np.zeros(0))
        th.append(np.zeros(s.n_p) if p is None else p)
        th.append(np.zeros(s.n_q) if q is None else q)
        th.append(np.zeros(1))  # output offset
        return np.concatenate(th).astype(float)

    def polys(self, theta) -> Polys:
        r, sl = self.raw(theta), self.raw_slices
        one = np.ones(1)
        return Polys(
            a=np.r_[one, r[sl["a"]]],
            b=r[sl["b"]].copy(),
            c=np.r_[one, r[sl["c"]]],
            d=np.r_[one, r[sl["d"]]],
            f=np.r_[one, r[sl["f"]]],
            nk=self.s.nk,
            knots=self.knots,
            values=r[sl["g"]].copy() if self.s.segments else None,
        )

    def _signals(self, theta):
        r, sl = self.raw(theta), self.raw_slices
        pol = self.polys(theta)
        x = self.u if self.phi is None else self.phi @ pol.values
        w = signal.lfilter(pol.b_full, pol.f, x)
        if self.s.n_p:
            w = w + signal.lfilter(r[sl["p"]], pol.f, self.delta)
        v = (signal.lfilter(pol.a, [1.0], self.y) if self.s.na else self.y) - w - r[sl["m"]][0]
        e = signal.lfilter(pol.d, pol.c, v)
        if self.s.n_q:
            e = e + signal.lfilter(r[sl["q"]], pol.c, self.delta)
        return pol, x, w, v, e

    def errors(self, theta) -> np.ndarray:
        return self._signals(theta)[-1]

    def jacobian_raw(self, theta) -> np.ndarray:
        """∂ε/∂(raw coefficients), N × n_raw, analytic (module docstring)."""
        s, sl = self.s, self.raw_slices
        pol, x, w, v, e = self._signals(theta)
        cf = np.convolve(pol.c, pol.f)
        jac = np.zeros((self.n, self.n_raw))
        if s.na:
            gy = signal.lfilter(pol.d, pol.c, self.y)
            for i in range(s.na):
                jac[:, sl["a"].start + i] = poly.shifted(gy, i + 1)
        gx = signal.lfilter(pol.d, cf, x)
        for j in range(s.nb):
            jac[:, sl["b"].start + j] = -poly.shifted(gx, s.nk + j)
        if s.nf:
            gw = signal.lfilter(pol.d, cf, w)
            for i in range(s.nf):
                jac[:, sl["f"].start + i] = poly.shifted(gw, i + 1)
        if s.nc:
            ge = signal.lfilter([1.0], pol.c, e)
            for i in range(s.nc):
                jac[:, sl["c"].start + i] = -poly.shifted(ge, i + 1)
        if s.nd:
            gv = signal.lfilter([1.0], pol.c, v)
            for i in range(s.nd):
                jac[:, sl["d"].start + i] = poly.shifted(gv, i + 1)
        if s.segments:
            jac[:, sl["g"]] = -signal.lfilter(np.convolve(pol.d, pol.b_full), cf, self.phi, axis=0)
        if s.n_p:
            gd = signal.lfilter(pol.d, cf, self.delta)
            for i in range(s.n_p):
                jac[:, sl["p"].start + i] = -poly.shifted(gd, i)
        if s.n_q:
            gq = signal.lfilter([1.0], pol.c, self.delta)
            for i in range(s.n_q):
                jac[:, sl["q"].start + i] = poly.shifted(gq, i)
        jac[:, sl["m"].start] = -signal.lfilter(pol.d, pol.c, np.ones(self.n))
        return jac

    def raw_derivative(self, theta) -> np.ndarray:
        """∂raw/∂θ: identity except the reflection-parametrised blocks (by
        complex step, the map being analytic) and, for Hammerstein, the last
        B coefficient (B(1) = F(1))."""
        ts, rs, s = self.theta_slices, self.raw_slices, self.s
        m = np.zeros((self.n_raw, self.n_theta))
        for key in ("a", "g", "p", "q", "m"):
            m[rs[key], ts[key]] = np.eye(ts[key].stop - ts[key].start)
        nb_free = ts["b"].stop - ts["b"].start
        m[rs["b"].start : rs["b"].start + nb_free, ts["b"]] = np.eye(nb_free)
        h = 1e-30
        for key in ("c", "d", "f"):
            th = theta[ts[key]].astype(complex)
            for i in range(th.size):
                t = th.copy()
                t[i] += 1j * h
                m[rs[key], ts[key].start + i] = np.imag(poly.step_up(np.tanh(t))[1:]) / h
        if s.segments:
            last = rs["b"].stop - 1
            m[last, ts["b"]] = -1.0
            m[last, ts["f"]] = np.sum(m[rs["f"], ts["f"]], axis=0)
        return m

    def jacobian(self, theta) -> np.ndarray:
        return self.jacobian_raw(theta) @ self.raw_derivative(theta)


def _slices(sizes: dict) -> dict:
    out, at = {}, 0
    for key, n in sizes.items():
        out[key] = slice(at, at + n)
        at += n
    return out


# --- starting points ------------------------------------------------------------------
def _lstsq(phi, target):
    return linalg.lstsq(phi, target, lapack_driver="gelsy")[0]


def arx_regressors(y, x, na: int, nb: int, nk: int) -> np.ndarray:
    """Columns [-y(t-1) … -y(t-na), x(t-nk) … x(t-nk-nb+1)] (zero
    prehistory) of the equation-error form A y = B x + e; every ARX, IV,
    ARMAX-start and delay regression here is built from it."""
    cols = [-poly.shifted(y, i + 1) for i in range(na)]
    cols += [poly.shifted(x, nk + j) for j in range(nb)]
    return np.column_stack(cols) if cols else np.zeros((len(y), 0))


def arx_ls(y, x, na: int, nb: int, nk: int):
    """Least-squares ARX: A y = B x + e. Returns (A monic, B from q^-nk)."""
    start = max(na, nb + nk - 1, 1)
    th = _lstsq(arx_regressors(y, x, na, nb, nk)[start:], y[start:])
    return np.r_[1.0, th[:na]], th[na:]


def refined_iv(y, x, nf: int, nb: int, nk: int, iterations: int = 4):
    """B/F by simplified refined instrumental variables (see module)."""
    f, b = arx_ls(y, x, nf, nb, nk)
    f = poly.stabilise(f)
    start = max(nf, nb + nk - 1, 1)
    for _ in range(iterations):
        if nf == 0:
            break
        yf = signal.lfilter([1.0], f, y)
        xf = signal.lfilter([1.0], f, x)
        wf = signal.lfilter([1.0], f, signal.lfilter(np.r_[np.zeros(nk), b], f, x))
        phi = arx_regressors(yf, xf, nf, nb, nk)[start:]
        zeta = arx_regressors(wf, xf, nf, nb, nk)[start:]  # instruments: the simulated output for y
        try:
            th = np.linalg.solve(zeta.T @ phi, zeta.T @ yf[start:])
        except np.linalg.LinAlgError:
            break
        if not np.all(np.isfinite(th)):
            break
        f, b = poly.stabilise(np.r_[1.0, th[:nf]]), th[nf:]
    return f, b


def _long_ar_innovations(v, order: int):
    phi = np.column_stack([-poly.shifted(v, i + 1) for i in range(order)])[order:]
    th = _lstsq(phi, v[order:])
    return signal.lfilter(np.r_[1.0, th], [1.0], v)


def long_arx_reduction(y, x, s: Structure, order: int = 20):
    """B/F of order (nb, nf) from a long ARX model: as the ARX order grows its
    plant is consistent whatever the noise, and IV on its noise-free
    simulated output reduces it (a start away from IV's basin)."""
    order = int(min(order, max(s.nf + s.nb + 2, len(y) // 50)))
    a_l, b_l = arx_ls(y, x, order, order, s.nk)
    w = signal.lfilter(np.r_[np.zeros(s.nk), b_l], poly.stabilise(a_l), x)
    return refined_iv(w, x, s.nf, s.nb, s.nk, iterations=8)


def hannan_rissanen(v, nc: int, nd: int):
    """ARMA D v = C e: (C, D), both stable, by Hannan–Rissanen."""
    if nc == 0 and nd == 0:
        return np.ones(1), np.ones(1)
    n = len(v)
    order = int(min(max(20, 3 * (nc + nd)), n // 10))
    e = _long_ar_innovations(v, order)
    start = order + max(nc, nd)
    cols = [-poly.shifted(v, i + 1) for i in range(nd)] + [poly.shifted(e, j + 1) for j in range(nc)]
    th = _lstsq(np.column_stack(cols)[start:], v[start:] - e[start:])
    d = poly.stabilise(np.r_[1.0, th[:nd]])
    c = poly.stabilise(np.r_[1.0, th[nd:]])
    return c, d


def armax_start(y, x, s: Structure):
    """ARMAX start: long-ARX innovations, then A y = B x + (C - 1) ê + e by LS."""
    order = int(min(max(20, 3 * (s.na + s.nb + s.nc)), len(y) // 10))
    a_long, b_long = arx_ls(y, x, order, order, s.nk)
    e = signal.lfilter(a_long, [1.0], y) - signal.lfilter(np.r_[np.zeros(s.nk), b_long], [1.0], x)
    start = order + max(s.na, s.nb + s.nk, s.nc)
    cols = [arx_regressors(y, x, s.na, s.nb, s.nk)] + [poly.shifted(e, j + 1)[:, None] for j in range(s.nc)]
    th = _lstsq(np.hstack(cols)[start:], y[start:] - e[start:])
    a = np.r_[1.0, th[: s.na]]
    b = th[s.na : s.na + s.nb]
    c = poly.stabilise(np.r_[1.0, th[s.na + s.nb :]])
    return a, b, c


# --- the fit -------------------------------------------------------------------------
def _polys(s: Structure, *, a=None, b=None, c=None, d=None, f=None, knots=None, values=None) -> Polys:
    one = np.ones(1)
    return Polys(
        a=one if a is None else np.asarray(a, float),
        b=np.zeros(s.nb) if b is None else np.asarray(b, float),
        c=one if c is None else np.asarray(c, float),
        d=one if d is None else np.asarray(d, float),
        f=one if f is None else np.asarray(f, float),
        nk=s.nk,
        knots=knots,
        values=values,
    )


def _plant_start(s: Structure, f, b, knots) -> Polys:
    """A start with plant B/F; for Hammerstein the identity map scaled so
    that B/F has unit static gain."""
    if not s.segments:
        return _polys(s, b=b, f=f)
    gain = float(np.sum(b) / np.sum(f))
    if not np.isfinite(gain) or abs(gain) < 1e-9:
        gain = 1.0
    return _polys(s, b=b / gain, f=f, knots=knots, values=gain * np.asarray(knots, float))


def starts(s: Structure, u, y, knots=None) -> dict:
    """Deterministic starting points, by name."""
    out = {}
    x = u  # Hammerstein: linear start, the map is the identity until fitted
    if s.na:  # ARMAX (A with or without C; D, F not used with A here)
        a, b, c = armax_start(y, x, s)
        c = c if s.nc else np.ones(1)
        out["long-ARX innovations"] = _polys(s, a=a, b=b, c=c)
        a2, b2 = arx_ls(y, x, s.na, s.nb, s.nk)
        out["ARX"] = _polys(s, a=a2, b=b2)
        return out
    f, b = refined_iv(y, x, s.nf, s.nb, s.nk)
    w = signal.lfilter(np.r_[np.zeros(s.nk), b], f, x)
    c, d = hannan_rissanen(y - w, s.nc, s.nd)
    base = _plant_start(s, f, b, knots)
    out["IV + Hannan-Rissanen"] = dc.replace(base, c=c, d=d)
    if s.nf:  # the plant of a long ARX model, reduced to nf by IV on its own simulated output
        f3, b3 = long_arx_reduction(y, x, s)
        w3 = signal.lfilter(np.r_[np.zeros(s.nk), b3], f3, x)
        c3, d3 = hannan_rissanen(y - w3, s.nc, s.nd)
        out["long-ARX reduction"] = dc.replace(_plant_start(s, f3, b3, knots), c=c3, d=d3)
    if s.nc or s.nd:
        out["white-noise start"] = base
    elif s.nf:  # OE: a second plant start, least-squares ARX (stabilised)
        f2, b2 = arx_ls(y, x, s.nf, s.nb, s.nk)
        out["ARX"] = _plant_start(s, poly.stabilise(f2), b2, knots)
    return out


def fit(s: Structure, u, y, *, knots=None, max_iterations: int = 200, restarts: bool = True) -> Fit:
    """Minimise the one-step prediction errors of ``s`` on scaled (u, y)
    (``restarts=False``: the first start only, as the order search does)."""
    pred = Predictor(s, u, y, knots)
    candidates = starts(s, u, y, knots)
    if not restarts:
        candidates = dict(list(candidates.items())[:1])
    results = {name: _minimise(pred, pred.theta_of(p0), max_iterations) for name, p0 in candidates.items()}
    if restarts and (s.nc or s.nd) and s.na == 0:
        # OE first, then the noise model of its residual, then the whole model
        oe_s = dc.replace(s, nc=0, nd=0)
        oe_pred = Predictor(oe_s, u, y, knots)
        oe = [
            _minimise(oe_pred, oe_pred.theta_of(p0), max_iterations)
            for p0 in starts(oe_s, u, y, knots).values()
        ]
        oe_fit, theta_oe = min(oe, key=lambda r: r[0].cost)
        c, d = hannan_rissanen(oe_pred.errors(theta_oe), s.nc, s.nd)
        p0 = dc.replace(oe_fit.polys, c=c, d=d)
        results["OE, then noise model"] = _minimise(pred, pred.theta_of(p0), max_iterations)
    best_name = min(results, key=lambda k: results[k][0].cost)
    best, theta = results[best_name]
    best.restart = best_name
    best.cost_per_restart = {k: float(r[0].cost) for k, r in results.items()}
    best.covariance = _covariance(pred, theta, best.cost)
    return best


def _covariance(pred: Predictor, theta, cost: float) -> dict:
    """λ (JᵀJ)⁻¹ of the raw coefficients at ``theta``, per block (a, b, c, d, f)."""
    if not np.isfinite(cost):
        return {}
    jr = pred.jacobian_raw(theta)
    full = cost * np.linalg.pinv(jr.T @ jr)
    return {key: full[pred.raw_slices[key], pred.raw_slices[key]] for key in ("a", "b", "c", "d", "f")}


def _minimise(pred: Predictor, theta0, max_iterations: int):
    n = pred.n
    scale = 1.0 / np.sqrt(n)

    def fun(th):
        return pred.errors(th) * scale

    def jac(th):
        return pred.jacobian(th) * scale

    with np.errstate(all="ignore"):
        r = optimize.least_squares(
            fun,
            theta0,
            jac=jac,
            method="lm",
            x_scale="jac",
            xtol=1e-8,
            ftol=1e-9,
            gtol=1e-8,
            max_nfev=max_iterations,
        )
    theta = r.x
    e = pred.errors(theta)
    cost = float(np.mean(e * e)) if np.all(np.isfinite(e)) else float("inf")
    f = Fit(
        polys=pred.polys(theta),
        cost=cost,
        converged=bool(r.status > 0),
        iterations=int(r.njev or 0),
        evaluations=int(r.nfev),
        message=str(r.message),
        restart="",
        cost_per_restart={},
    )
    return f, theta
