"""Discrete linear controllers (PID with filtered derivative, FOPID) as one
law and one Drake LeafSystem (``docs/identification.md``).

A continuous controller C(s) (python-control state space, see
:mod:`.fractional`) is discretised at the controller's sample time with
Tustin's method (``scipy.signal.cont2discrete``, ``bilinear``): it maps the
stable left half-plane into the unit disc, so every stable Oustaloup section
stays stable at any sample time, which ZOH of a 23-state FOPID does not
improve on and forward Euler would break. Then per update::

    e_k = r_k - y_k
    u_k = clamp(C x_k + D e_k + u_ff, u_min, u_max)
    x_{k+1} = A x_k + B e_k        unless the clamp is active and e_k pushes
                                    further into it (conditional integration)

The command is held between updates (zero-order hold); the output depends on
the state only, so a controller never forms an algebraic loop with a
biproper plant.
"""

import dataclasses as dc
import math

import control as ct
import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem
from scipy.signal import cont2discrete


@dc.dataclass(frozen=True)
class DiscreteLti:
    """x_{k+1} = A x + B e, u = C x + D e, sample time ``dt`` (SISO; ``c``
    is a 1-D row)."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: float
    dt: float
    dc_sign: float = 1.0
    """Sign of the controller's low-frequency gain (which way e pushes u)."""

    @property
    def n(self) -> int:
        return self.a.shape[0]


def discretize(sys: ct.StateSpace, dt: float) -> DiscreteLti:
    """Tustin discretisation of a SISO continuous controller."""
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"controller sample time must be > 0, got {dt}")
    sys = ct.ss(sys)
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise ValueError("discretize expects a SISO controller")
    if sys.nstates == 0:
        d = float(np.asarray(sys.D).item())
        return DiscreteLti(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros(0), d, dt, float(np.sign(d) or 1))
    a, b, c, d, _ = cont2discrete((sys.A, sys.B, sys.C, sys.D), dt, method="bilinear")
    c = np.asarray(c, dtype=float).reshape(-1)
    w = np.logspace(-6, 0, 7) / dt
    low = np.real(sys(1j * w[0]))
    sign = float(np.sign(np.asarray(low).item()) or 1.0)
    return DiscreteLti(np.asarray(a), np.asarray(b), np.asarray(c), float(np.asarray(d).item()), dt, sign)


def lti_update(law: DiscreteLti, x, e: float, u_min: float, u_max: float, u_ff: float = 0.0):
    """One update: (u_k, x_{k+1}) for error ``e`` (see the module docstring)."""
    x = np.asarray(x, dtype=float)
    raw = float(law.c @ x) + law.d * e + u_ff if law.n else law.d * e + u_ff
    u = min(max(raw, u_min), u_max)
    pushing = law.dc_sign * e
    frozen = (raw > u_max and pushing > 0) or (raw < u_min and pushing < 0)
    x_next = x if frozen or not law.n else law.a @ x + law.b[:, 0] * e
    return u, x_next


class LtiController(LeafSystem):
    """A discrete SISO linear controller (PID, FOPID) with output limits.

    .. pydrake_system::

        name: LtiController
        input_ports:
        - reference
        - measurement
        output_ports:
        - command

    - ``reference`` (1) and ``measurement`` (1): r and y, same units.
    - ``command`` (1): u, held between updates, within [u_min, u_max].

    Updates every ``law.dt`` seconds from t = 0. State: [controller state
    (law.n), last command].
    """

    def __init__(self, *, law: DiscreteLti, u_min: float = -np.inf, u_max: float = np.inf, u_initial=0.0):
        super().__init__()
        if not u_min < u_max:
            raise ValueError(f"u_min must be < u_max, got [{u_min}, {u_max}]")
        self._law = law
        self._lim = (float(u_min), float(u_max))
        self._r = self.DeclareVectorInputPort("reference", 1)
        self._y = self.DeclareVectorInputPort("measurement", 1)
        init = np.zeros(law.n + 1)
        init[-1] = u_initial
        self._state = self.DeclareDiscreteState(init)
        self.DeclarePeriodicDiscreteUpdateEvent(law.dt, 0.0, self._update)
        self.DeclareVectorOutputPort(
            "command", BasicVector(1), self._calc, {self.discrete_state_ticket(self._state)}
        )

    @property
    def law(self) -> DiscreteLti:
        return self._law

    def _update(self, context, discrete_state):
        v = context.get_discrete_state(self._state).get_value()
        e = float(self._r.Eval(context)[0] - self._y.Eval(context)[0])
        if not math.isfinite(e):  # a NaN measurement must never reach the actuator
            u, x = self._lim[0] if math.isfinite(self._lim[0]) else 0.0, v[:-1]
        else:
            u, x = lti_update(self._law, v[:-1], e, *self._lim)
        discrete_state.get_mutable_vector(self._state).SetFromVector(np.r_[x, u])

    def _calc(self, context, output):
        output.SetAtIndex(0, context.get_discrete_state(self._state).get_value()[-1])
