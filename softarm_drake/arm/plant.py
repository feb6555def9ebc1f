"""The reduced pneumatic arm plant as a Drake LeafSystem (``docs/model.md``)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from softarm_drake.arm import dynamics
from softarm_drake.arm.params import N_CHANNELS, ArmModel


def declare_arm_outputs(system: LeafSystem, calc_tip, calc_config, calc_pressure) -> None:
    """The outputs every arm plant has (``tip_position`` (3, m),
    ``configuration`` (3), ``chamber_pressure`` (5, Pa)), each a function
    of the state alone, so no plant has direct feedthrough."""
    deps = {system.all_state_ticket()}
    system.DeclareVectorOutputPort("tip_position", 3, calc_tip, deps)
    system.DeclareVectorOutputPort("configuration", 3, calc_config, deps)
    system.DeclareVectorOutputPort("chamber_pressure", N_CHANNELS, calc_pressure, deps)


class Homing:
    """A plant's (or valve bank's) home: the pressures (5, Pa) it rests
    under at the start of every run, a numeric parameter of its Context, and
    an initialization event that puts the state there. So a plain
    ``Simulator.Initialize()`` starts a trial from home, as an operator who
    homed the arm and let it settle, with nothing done outside the Context.

    ``at_home(pressures) -> state vector`` gives the state; the event writes
    it into the system's discrete state ``xd`` (an index) or, with
    ``xd=None``, its continuous state. Initialization unrestricted updates
    run before the discrete ones, so every other system's initialization
    (the camera clearing its frames, the controller its trial) sees the
    homed state."""

    def __init__(self, system: LeafSystem, home_pressure, at_home, xd):
        home = np.asarray(home_pressure, dtype=float)
        if home.shape != (N_CHANNELS,) or not np.all(np.isfinite(home)):
            raise ValueError(f"home_pressure must be {N_CHANNELS} finite pressures (Pa), got {home_pressure}")
        self.default = home.copy()  # the home a new Context has
        self._index = system.DeclareNumericParameter(BasicVector(home))
        self._at_home = at_home
        self._xd = xd
        system.DeclareInitializationUnrestrictedUpdateEvent(self._go_home)

    def get(self, context) -> np.ndarray:
        """The home pressures (5, Pa) in ``context``."""
        return np.array(context.get_numeric_parameter(self._index).get_value())

    def set(self, context, pressures) -> None:
        """Change the home in ``context`` (it applies at the next ``Initialize``)."""
        p = np.asarray(pressures, dtype=float)
        if p.shape != (N_CHANNELS,) or not np.all(np.isfinite(p)):
            raise ValueError(f"home pressures must be {N_CHANNELS} finite numbers (Pa), got {pressures!r}")
        context.get_mutable_numeric_parameter(self._index).SetFromVector(p)

    def _go_home(self, context, state) -> None:
        x = self._at_home(self.get(context))
        if self._xd is None:
            state.get_mutable_continuous_state().SetFromVector(x)
        else:
            state.get_mutable_discrete_state(self._xd).SetFromVector(x)


class PneumaticArmPlant(LeafSystem):
    """Reduced model of the soft arm: chamber pressures, elongation and
    bending (equations in :mod:`softarm_drake.arm.params`), integrated by
    :func:`softarm_drake.arm.dynamics.step` (discrete, fixed-step RK4, like
    MultibodyPlant's ``time_step``) or by Drake's integrator (``time_step=0``)
    from :func:`softarm_drake.arm.dynamics.derivatives`.

    In discrete mode the state advances at ``(n + 1/2) time_step``, staggered
    from the digital events (see :mod:`softarm_drake.timeline`).

    .. pydrake_system::

        name: PneumaticArmPlant
        input_ports:
        - valve_pressure
        output_ports:
        - tip_position
        - configuration
        - chamber_pressure
        - state

    - ``valve_pressure`` (5, Pa): pressure delivered by each valve
      (pea, b1, b2, b3, b4).
    - ``tip_position`` (3, m): centre of the tip ball in frame A.
    - ``configuration`` (3): PEA length l (m), bending beta_x, beta_y (rad).
    - ``chamber_pressure`` (5, Pa): gauge pressure in each chamber.
    - ``state`` (14): the full state (layout in :mod:`.dynamics`).

    With ``home_pressure`` (5, Pa) the plant homes at every initialization:
    the static equilibrium under those pressures (:class:`Homing`,
    ``homing.set(context, p)`` moves the home); without it the state stays
    as set.
    """

    def __init__(self, *, model: ArmModel, time_step: float, home_pressure=None):
        super().__init__()
        if not np.isfinite(time_step) or time_step < 0:
            raise ValueError(f"time_step must be >= 0, got {time_step!r}")
        self._model = model
        self._h = float(time_step)
        self._input = self.DeclareVectorInputPort("valve_pressure", N_CHANNELS)
        x0 = dynamics.equilibrium_state(model, np.zeros(N_CHANNELS))
        if self._h > 0:
            self._xd = self.DeclareDiscreteState(x0)
            self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.5 * self._h, self._update)
            self.DeclareStateOutputPort("state", self._xd)
        else:
            self.DeclareContinuousState(BasicVector(x0), dynamics.NQ, dynamics.NQ, 8)
            self.DeclareVectorOutputPort(
                "state",
                dynamics.NX,
                lambda c, o: o.SetFromVector(self._state(c)),
                {self.all_state_ticket()},
            )
        declare_arm_outputs(self, self._calc_tip, self._calc_config, self._calc_pressure)
        self.homing = None
        if home_pressure is not None:
            self.homing = Homing(
                self,
                home_pressure,
                lambda p: dynamics.equilibrium_state(model, p),
                self._xd if self._h > 0 else None,
            )

    @property
    def model(self) -> ArmModel:
        return self._model

    @property
    def time_step(self) -> float:
        return self._h

    def _state(self, context) -> np.ndarray:
        if self._h > 0:
            return context.get_discrete_state(self._xd).get_value()
        return context.get_continuous_state_vector().CopyToVector()

    def get_state(self, context) -> np.ndarray:
        """A copy of the 14-vector state in ``context``."""
        return np.array(self._state(context))

    def set_state(self, context, x) -> None:
        """Overwrite the state in ``context`` (e.g. to re-home between trials)."""
        x = np.asarray(x, dtype=float)
        if x.shape != (dynamics.NX,) or not np.all(np.isfinite(x)):
            raise ValueError(f"arm state must be {dynamics.NX} finite numbers")
        if self._h > 0:
            context.get_mutable_discrete_state(self._xd).SetFromVector(x)
        else:
            context.get_mutable_continuous_state_vector().SetFromVector(x)

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._xd).get_value()
        u = self._input.Eval(context)
        discrete_state.get_mutable_vector(self._xd).SetFromVector(dynamics.step(self._model, x, u, self._h))

    def DoCalcTimeDerivatives(self, context, derivatives):
        x = context.get_continuous_state_vector().CopyToVector()
        u = self._input.Eval(context)
        derivatives.get_mutable_vector().SetFromVector(dynamics.derivatives(self._model, x, u))

    def _calc_tip(self, context, output):
        output.SetFromVector(dynamics.tip_position(self._model, self._state(context)))

    def _calc_config(self, context, output):
        output.SetFromVector(dynamics.configuration(self._model, self._state(context)))

    def _calc_pressure(self, context, output):
        output.SetFromVector(self._state(context)[dynamics.P])
