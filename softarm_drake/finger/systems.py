"""Drake LeafSystems of the finger actuator rig (``docs/identification.md``).

All run on the same 1 ms tick (``PwmLoopParams.tick_s``): discrete updates
at a tick read every state from before it, so the valve pair acts on the
sensor reading of the previous tick, as an MCU interrupt would.
"""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from softarm_drake.finger import model as fm


class SolenoidValvePair(LeafSystem):
    """Inflate + exhaust on/off valves driven by the MCU's PWM pressure loop
    (law in :mod:`softarm_drake.finger.model`).

    .. pydrake_system::

        name: SolenoidValvePair
        input_ports:
        - pressure_setpoint
        - pressure_sensor
        output_ports:
        - valve_state

    - ``pressure_setpoint`` (1, Pa): clamped to [0, max_pressure_pa]; NaN
      exhausts.
    - ``pressure_sensor`` (1, Pa): the MCU's chamber-pressure reading.
    - ``valve_state`` (2): (inflate open, exhaust open), each 0 or 1.

    State: [duty of the current PWM period, tick index in it, s_in, s_ex].
    """

    def __init__(self, *, loop: fm.PwmLoopParams, max_pressure_pa: float):
        super().__init__()
        self._loop = loop
        self._max = float(max_pressure_pa)
        self._ticks = int(round(loop.pwm_period_s / loop.tick_s))
        self._set = self.DeclareVectorInputPort("pressure_setpoint", 1)
        self._sensor = self.DeclareVectorInputPort("pressure_sensor", 1)
        self._state = self.DeclareDiscreteState(np.array([0.0, -1.0, 0.0, 0.0]))
        self.DeclarePeriodicDiscreteUpdateEvent(loop.tick_s, 0.0, self._update)
        self.DeclareVectorOutputPort(
            "valve_state", BasicVector(2), self._calc, {self.discrete_state_ticket(self._state)}
        )

    def _update(self, context, discrete_state):
        duty, tick, _, _ = context.get_discrete_state(self._state).get_value()
        tick = (int(tick) + 1) % self._ticks
        if tick == 0:
            sp = float(self._set.Eval(context)[0])
            sp = min(max(sp, 0.0), self._max) if np.isfinite(sp) else float("nan")
            duty = fm.pwm_duty(self._loop, sp, float(self._sensor.Eval(context)[0]))
        s_in, s_ex = fm.valve_states(self._loop, duty, tick)
        discrete_state.get_mutable_vector(self._state).SetFromVector([duty, tick, s_in, s_ex])

    def _calc(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._state).get_value()[2:4])


class FingerActuatorPlant(LeafSystem):
    """The reduced finger actuator (equations in
    :mod:`softarm_drake.finger.model`), discrete at ``time_step`` (RK4).

    .. pydrake_system::

        name: FingerActuatorPlant
        input_ports:
        - valve_state
        output_ports:
        - chamber_pressure
        - deformation
        - state

    - ``valve_state`` (2): inflate and exhaust valve open (0/1).
    - ``chamber_pressure`` (1, Pa), ``deformation`` (1, m): the true values.
    - ``state`` (3): (p, d, ḋ).
    """

    def __init__(self, *, params: fm.FingerParams, time_step: float, initial_pressure_pa: float = 0.0):
        super().__init__()
        self._p = params
        self._k = fm.kernel_params(params)
        self._h = float(time_step)
        self._valves = self.DeclareVectorInputPort("valve_state", 2)
        d0 = float(fm.static_deformation(initial_pressure_pa))
        self._x = self.DeclareDiscreteState(np.array([initial_pressure_pa, d0, 0.0]))
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.0, self._update)
        ticket = {self.discrete_state_ticket(self._x)}
        self.DeclareVectorOutputPort(
            "chamber_pressure", 1, lambda c, o: o.SetAtIndex(0, self._get(c)[0]), ticket
        )
        self.DeclareVectorOutputPort("deformation", 1, lambda c, o: o.SetAtIndex(0, self._get(c)[1]), ticket)
        self.DeclareStateOutputPort("state", self._x)

    def _get(self, context):
        return context.get_discrete_state(self._x).get_value()

    def _update(self, context, discrete_state):
        x = fm.step(self._p, self._get(context), self._valves.Eval(context), self._h, k=self._k)
        discrete_state.get_mutable_vector(self._x).SetFromVector(x)


class NoisySensor(LeafSystem):
    """y = u + n(t): additive Gaussian noise, a fresh draw each ``period_s``
    (the noise is drawn up front from ``seed`` so every run is repeatable).

    .. pydrake_system::

        name: NoisySensor
        input_ports:
        - u
        output_ports:
        - y
    """

    def __init__(self, *, sigma: float, period_s: float, seed: int, duration_s: float = 600.0):
        super().__init__()
        n = int(np.ceil(duration_s / period_s)) + 1
        self._noise = sigma * np.random.default_rng(seed).standard_normal(n) if sigma > 0 else np.zeros(1)
        self._period = float(period_s)
        self._u = self.DeclareVectorInputPort("u", 1)
        self.DeclareVectorOutputPort("y", 1, self._calc)

    def _calc(self, context, output):
        k = int(context.get_time() / self._period + 1e-9) % len(self._noise)
        output.SetAtIndex(0, self._u.Eval(context)[0] + self._noise[k])
