"""An arm whose physics was written elsewhere: a Cosserat rod simulated by
PyElastica (Gazzola lab, MIT licence), actuated by its own pneumatic
chambers (``docs/control.md``, *Arms the controller was not designed on*).

The controller's design model (:mod:`softarm_drake.arm.dynamics`) is a
reduced, lumped model. A controller or a fit validated only on that model
has proved little about a real arm, so this plant differs from it in the
ways a real arm does, with the rod physics taken from a third-party library
rather than from this project's equations:

* **distributed elasticity and extra modes**: one Cosserat rod of
  ``n_elements`` (stretch, shear, bend, twist), PEA1 / PBA / PEA2 as
  consecutive element ranges, gravity along +z of frame A, Rayleigh-type
  damping (PyElastica's ``AnalyticalLinearDamper``); the higher bending and
  axial modes of the rod are all there;
* **pneumatic actuation as intrinsic strain**: the ``pea`` chamber pressure
  sets the rest stretch of both PEAs (no extension below
  ``preload_pa``, then a power law to ``full_stretch`` at the rated
  pressure), the bellows set the rest curvature of the PBA elements
  (``a_x = p_b2 - p_b4`` bends towards +x, ``a_y = p_b1 - p_b3`` towards +y);
* **pressure-stiffened segments**: each actuated segment's stretch, shear and
  bend stiffness grows by ``stiffening_per_rated`` per rated pressure;
* **chambers that fill faster than they exhaust**: first-order chamber
  pressures with separate fill and exhaust time constants per channel.

The rod's state (positions, velocities, directors, angular velocities) and
the chamber pressures are Drake discrete state; each tick loads them into
PyElastica's rod, takes ``substeps`` PositionVerlet steps and writes them
back, so the Context holds everything and two contexts never share a rod.
PyElastica is imported when the plant is built (``plant: !CosseratPlant {}``),
with a clear message if it is missing.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from softarm_drake.arm import kinematics
from softarm_drake.arm.cosserat_params import CosseratArmParams, validate_cosserat
from softarm_drake.arm.params import N_CHANNELS
from softarm_drake.arm.plant import Homing, declare_arm_outputs


def _import_elastica():
    try:
        import elastica
    except ImportError as exc:  # pragma: no cover - the package pins it
        raise RuntimeError(
            "plant !CosseratPlant needs PyElastica (pip install pyelastica); "
            "it is a dependency of softarm_drake"
        ) from exc
    return elastica


#: how close (m) the homed rod's settled tip comes to the start's height
HOMING_TOLERANCE_M = 1e-4


class _Rod:
    """PyElastica's rod and stepper, and the pressure -> strain law."""

    def __init__(self, p: CosseratArmParams, gravity_m_s2: float):
        ea = _import_elastica()

        class _Sim(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.Damping):
            pass

        self.p = p
        n = int(p.n_elements)
        npea = int(p.pea_elements)
        length = p.rest_length_m
        rod = ea.CosseratRod.straight_rod(
            n,
            np.zeros(3),
            np.array([0.0, 0.0, 1.0]),
            np.array([1.0, 0.0, 0.0]),
            length,
            p.radius_m,
            p.density_kg_m3,
            youngs_modulus=p.pea_youngs_modulus_pa,
            shear_modulus=p.pea_youngs_modulus_pa * p.shear_ratio,
        )
        self.pea = np.r_[0:npea, n - npea : n]  # element indices of PEA1 and PEA2
        self.pba_voronoi = np.arange(npea - 1, n - npea)  # the joints inside and at the ends of the PBA
        # stiffness: the PBA's bending is softer; remember the unstiffened matrices
        rod.shear_matrix[:] *= p.axial_ratio
        bend = rod.bend_matrix.copy()
        bend[:, :, self.pba_voronoi] *= p.pba_youngs_modulus_pa / p.pea_youngs_modulus_pa
        self.bend0 = bend
        self.shear0 = rod.shear_matrix.copy()
        rod.bend_matrix[:] = bend
        self.rod = rod
        sim = _Sim()
        sim.append(rod)
        sim.constrain(rod).using(
            ea.OneEndFixedBC, constrained_position_idx=(0,), constrained_director_idx=(0,)
        )
        if gravity_m_s2:
            sim.add_forcing_to(rod).using(ea.GravityForces, acc_gravity=np.array([0.0, 0.0, gravity_m_s2]))
        sim.dampen(rod).using(
            ea.AnalyticalLinearDamper, uniform_damping_constant=p.damping_per_s, time_step=p.time_step_s
        )
        sim.finalize()
        self.sim = sim
        self.stepper = ea.PositionVerlet()
        self.sizes = (
            rod.position_collection.size,
            rod.velocity_collection.size,
            rod.director_collection.size,
            rod.omega_collection.size,
        )

    # --- state <-> vector --------------------------------------------------------------
    @property
    def n_state(self) -> int:
        return sum(self.sizes)

    def pack(self) -> np.ndarray:
        r = self.rod
        return np.concatenate(
            [
                r.position_collection.ravel(),
                r.velocity_collection.ravel(),
                r.director_collection.ravel(),
                r.omega_collection.ravel(),
            ]
        )

    def load(self, x) -> None:
        r = self.rod
        parts = np.split(np.asarray(x, dtype=float), np.cumsum(self.sizes)[:-1])
        for arr, v in zip(
            (r.position_collection, r.velocity_collection, r.director_collection, r.omega_collection),
            parts,
            strict=True,
        ):
            arr[...] = v.reshape(arr.shape)

    # --- actuation ------------------------------------------------------------------------
    def stretch(self, p_pea: float) -> float:
        p = self.p
        x = max(p_pea - p.preload_pa, 0.0) / (p.rated_pressure_pa - p.preload_pa)
        return p.full_stretch * x**p.stretch_exponent

    def actuate(self, chambers) -> None:
        """Rest strains and stiffness from the chamber pressures (5, Pa)."""
        p = self.p
        r = self.rod
        pea, b1, b2, b3, b4 = (float(v) for v in chambers)
        r.rest_sigma[:] = 0.0
        r.rest_sigma[2, self.pea] = self.stretch(pea)
        k = p.full_bend_curvature_1_m / p.rated_pressure_pa
        r.rest_kappa[:] = 0.0
        # kappa_1 about d1 (= x at rest) bends in the y-z plane, kappa_2 about d2 in the x-z plane
        r.rest_kappa[0, self.pba_voronoi] = -k * (b1 - b3)
        r.rest_kappa[1, self.pba_voronoi] = k * (b2 - b4)
        s_pea = 1.0 + p.stiffening_per_rated * max(pea, 0.0) / p.rated_pressure_pa
        s_pba = 1.0 + p.stiffening_per_rated * max(b1 + b2 + b3 + b4, 0.0) / p.rated_pressure_pa
        r.shear_matrix[:] = self.shear0
        r.shear_matrix[:, :, self.pea] *= s_pea
        r.bend_matrix[:] = self.bend0
        r.bend_matrix[:, :, self.pba_voronoi] *= s_pba

    def advance(self, duration: float) -> None:
        steps = max(1, int(round(duration / self.p.time_step_s)))
        dt = duration / steps
        t = 0.0
        for _ in range(steps):
            t = self.stepper.step(self.sim, t, dt)

    def tip(self) -> np.ndarray:
        return np.array(self.rod.position_collection[:, -1])


class CosseratArmPlant(LeafSystem):
    """A Cosserat-rod arm (PyElastica) with pneumatic chambers, with the
    ports of :class:`~softarm_drake.arm.plant.PneumaticArmPlant` (module
    docstring: what differs from the design model).

    .. pydrake_system::

        name: CosseratArmPlant
        input_ports:
        - valve_pressure
        output_ports:
        - tip_position
        - configuration
        - chamber_pressure

    - ``valve_pressure`` (5, Pa): pressure delivered by each valve.
    - ``tip_position`` (3, m): the rod's end in frame A (the tip ball's centre).
    - ``configuration`` (3): the reduced model's (l, beta_x, beta_y) that
      puts its tip there (inverse kinematics; for display and logs).
    - ``chamber_pressure`` (5, Pa): the chambers' gauge pressures.

    State: the rod (PyElastica's collections, flattened) and the chamber
    pressures, as discrete state advanced every ``time_step`` at
    ``(n + 1/2) time_step`` like the design plant.

    With ``home = (start tip (3, m), guess (5, Pa))`` the rod homes at every
    initialization: at rest under :meth:`holding_pressures` of that start
    (:class:`~softarm_drake.arm.plant.Homing`).
    """

    def __init__(self, *, params: CosseratArmParams, time_step: float, gravity_m_s2: float, home=None):
        super().__init__()
        validate_cosserat(params)
        if not (math.isfinite(time_step) and time_step > 0):
            raise ValueError("plant !CosseratPlant needs a discrete station (simulation.time_step_s > 0)")
        self._p = params
        self._h = float(time_step)
        self._rod = _Rod(params, gravity_m_s2)
        self._fill = np.exp(-self._h / np.asarray(params.fill_time_constant_s))
        self._exhaust = np.exp(-self._h / np.asarray(params.exhaust_time_constant_s))
        self._input = self.DeclareVectorInputPort("valve_pressure", N_CHANNELS)
        self._rest: dict[tuple, np.ndarray] = {}
        self._holding: dict[tuple, np.ndarray] = {}
        x0 = np.concatenate([self.rest_state(np.zeros(N_CHANNELS)), np.zeros(N_CHANNELS)])
        self._xd = self.DeclareDiscreteState(x0)
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.5 * self._h, self._update)
        declare_arm_outputs(self, self._calc_tip, self._calc_config, self._calc_pressure)
        self.homing = None
        if home is not None:  # (start tip (3, m), the design model's holding pressures (5, Pa))
            self.homing = Homing(self, self.holding_pressures(*home), self._home_state, self._xd)

    @property
    def params(self) -> CosseratArmParams:
        return self._p

    def rest_state(self, chambers) -> np.ndarray:
        """The rod at rest under constant chamber pressures: settled for
        ``settle_s``, its velocities halved every 0.05 s so that it comes to
        rest instead of ringing (cached: a pure function)."""
        key = tuple(np.round(np.asarray(chambers, dtype=float), 6))
        if key not in self._rest:
            rod = self._rod
            n = int(self._p.n_elements)
            stretch = np.ones(n)
            stretch[rod.pea] += rod.stretch(key[0])
            z = np.concatenate([[0.0], np.cumsum(rod.rod.rest_lengths * stretch)])
            rod.rod.position_collection[:] = np.vstack([np.zeros(n + 1), np.zeros(n + 1), z])
            rod.rod.velocity_collection[:] = 0.0
            rod.rod.omega_collection[:] = 0.0
            rod.rod.director_collection[:] = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])[:, :, None]
            rod.actuate(key)
            for _ in range(int(math.ceil(self._p.settle_s / 0.05))):
                rod.advance(0.05)
                rod.rod.velocity_collection[:] *= 0.5  # extra damping: settle, do not ring
                rod.rod.omega_collection[:] *= 0.5
            self._rest[key] = rod.pack()
        return self._rest[key].copy()

    def _home_state(self, chambers) -> np.ndarray:
        """The rod at rest under ``chambers`` (5, Pa), the chambers at them."""
        chambers = np.asarray(chambers, dtype=float)
        return np.concatenate([self.rest_state(chambers), chambers])

    def set_rest(self, context, chambers) -> None:
        """Put the rod at rest under ``chambers`` (5, Pa) in ``context`` now."""
        context.get_mutable_discrete_state(self._xd).SetFromVector(self._home_state(chambers))

    def holding_pressures(self, start_m, guess) -> np.ndarray:
        """Chamber pressures (5, Pa) that home the rod's tip to the height of
        ``start_m``: the bellows of ``guess`` (the controller's model's
        holding pressures, as an operator would apply them) and the ``pea``
        pressure found by the secant method on the settled tip (cached)."""
        key = (tuple(np.round(np.asarray(start_m, dtype=float), 9)), tuple(np.round(guess, 6)))
        if key in self._holding:
            return self._holding[key].copy()
        target_z = float(start_m[2])
        p = np.asarray(guess, dtype=float).copy()

        def height(pea):
            q = p.copy()
            q[0] = pea
            return self.static_tip(q)[2] - target_z

        a, b = p[0], p[0] * 1.1 + 200.0
        fa, fb = height(a), height(b)
        for _ in range(8):
            if abs(fb) < HOMING_TOLERANCE_M or fb == fa:
                break
            a, b, fa = b, b - fb * (b - a) / (fb - fa), fb
            b = float(np.clip(b, 0.0, self._p.rated_pressure_pa))
            fb = height(b)
        if abs(fb) >= HOMING_TOLERANCE_M:  # the secant stalled (a guess below the preload: flat height)
            b = self._bracketed_pea(height)
        p[0] = b
        self._holding[key] = p
        return p.copy()

    def _bracketed_pea(self, height) -> float:
        """The ``pea`` pressure where ``height`` (settled tip z minus the
        start's, non-decreasing in the pressure) crosses 0, by scipy's
        ``brentq`` on [0, rated pressure]: the secant above starts from the
        design model's guess and stalls where the rod's height is flat (below
        its preload). A start below the rod's rest homes at 0; one above its
        rated extension at the rated pressure."""
        from scipy.optimize import brentq

        hi = float(self._p.rated_pressure_pa)
        if height(0.0) >= 0.0:
            return 0.0
        if height(hi) <= 0.0:
            return hi
        return float(brentq(height, 0.0, hi, xtol=1.0))

    def static_tip(self, chambers) -> np.ndarray:
        """The settled tip under constant chamber pressures."""
        self._rod.load(self.rest_state(chambers))
        return self._rod.tip()

    def _split(self, context):
        x = context.get_discrete_state(self._xd).get_value()
        return x[:-N_CHANNELS], x[-N_CHANNELS:]

    def _update(self, context, discrete_state):
        rod_x, chambers = self._split(context)
        valve = np.asarray(self._input.Eval(context), dtype=float)
        valve = np.where(np.isfinite(valve), valve, 0.0)
        a = np.where(valve >= chambers, self._fill, self._exhaust)
        new_chambers = valve + a * (chambers - valve)
        rod = self._rod
        rod.load(rod_x)
        rod.actuate(0.5 * (chambers + new_chambers))
        rod.advance(self._h)
        out = rod.pack()
        if not np.all(np.isfinite(out)):
            out = np.full_like(out, np.nan)  # a diverged rod shows as NaN, never as a made-up pose
        discrete_state.get_mutable_vector(self._xd).SetFromVector(np.concatenate([out, new_chambers]))

    def _calc_tip(self, context, output):
        n1 = int(self._p.n_elements) + 1
        rod_x, _ = self._split(context)
        pos = rod_x[: 3 * n1].reshape(3, n1)
        output.SetFromVector(pos[:, -1])

    def _calc_config(self, context, output):
        n1 = int(self._p.n_elements) + 1
        rod_x, _ = self._split(context)
        tip = rod_x[: 3 * n1].reshape(3, n1)[:, -1]
        l, beta = kinematics.config_from_tip(tip[None])
        cfg = np.array([l[0], beta[0, 0], beta[0, 1]])
        output.SetFromVector(np.where(np.isfinite(cfg), cfg, np.nan))

    def _calc_pressure(self, context, output):
        output.SetFromVector(self._split(context)[1])
