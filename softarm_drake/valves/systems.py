"""The proportional valve bank as a Drake LeafSystem (``docs/model.md``)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from softarm_drake.arm.params import N_CHANNELS
from softarm_drake.arm.plant import Homing
from softarm_drake.valves import proportional as pv


class ProportionalValveBank(LeafSystem):
    """Five SMC ITV2050 regulators: eq. 2, dead zone, DAC quantisation,
    [0, P_max] clamp and a first-order response (model in
    :mod:`softarm_drake.valves.proportional`).

    Discrete (``time_step > 0``, updates at ``(n + 1/2) time_step`` with the
    exact ZOH solution of the lag) or continuous (``time_step = 0``).

    .. pydrake_system::

        name: ProportionalValveBank
        input_ports:
        - pressure_command
        output_ports:
        - pressure
        - voltage

    - ``pressure_command`` (5, Pa): set-points; NaN, inf and negative values
      vent the channel.
    - ``pressure`` (5, Pa): delivered pressure, never NaN or negative.
    - ``voltage`` (5, V): the quantised DAC voltage eq. 2 asks for.

    With ``home_pressure`` (5, Pa) the bank delivers those pressures at
    every initialization (:class:`~softarm_drake.arm.plant.Homing`).
    """

    def __init__(self, *, params: pv.ValveParams, time_step: float, home_pressure=None):
        super().__init__()
        pv.validate_valve_params(params)
        self._p = params
        self._bank = pv.bank(params)  # resolved per channel once
        self._h = float(time_step)
        self._cmd = self.DeclareVectorInputPort("pressure_command", N_CHANNELS)
        if self._h > 0:
            self._xd = self.DeclareDiscreteState(N_CHANNELS)
            self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.5 * self._h, self._update)
            self.DeclareStateOutputPort("pressure", self._xd)
        else:
            self.DeclareContinuousState(BasicVector(np.zeros(N_CHANNELS)), 0, 0, N_CHANNELS)
            self.DeclareVectorOutputPort(
                "pressure",
                N_CHANNELS,
                lambda c, o: o.SetFromVector(self._state(c)),
                {self.all_state_ticket()},
            )
        self.DeclareVectorOutputPort(
            "voltage",
            N_CHANNELS,
            lambda c, o: o.SetFromVector(pv.pressure_to_voltage(self._bank, self._cmd.Eval(c))),
        )
        self.homing = None
        if home_pressure is not None:
            self.homing = Homing(self, home_pressure, self._deliverable, self._xd if self._h > 0 else None)

    def _deliverable(self, pressure) -> np.ndarray:
        return np.clip(np.nan_to_num(np.asarray(pressure, dtype=float)), 0, self._p.pressure_max_pa)

    @property
    def params(self) -> pv.ValveParams:
        return self._p

    def _state(self, context):
        if self._h > 0:
            return context.get_discrete_state(self._xd).get_value()
        return context.get_continuous_state_vector().CopyToVector()

    def set_pressure(self, context, pressure) -> None:
        """Set the delivered pressures (e.g. when re-homing)."""
        p = self._deliverable(pressure)
        if self._h > 0:
            context.get_mutable_discrete_state(self._xd).SetFromVector(p)
        else:
            context.get_mutable_continuous_state_vector().SetFromVector(p)

    def _update(self, context, discrete_state):
        v = context.get_discrete_state(self._xd).get_value()
        discrete_state.get_mutable_vector(self._xd).SetFromVector(
            pv.valve_step(self._bank, v, self._cmd.Eval(context), self._h)
        )

    def DoCalcTimeDerivatives(self, context, derivatives):
        v = context.get_continuous_state_vector().CopyToVector()
        derivatives.get_mutable_vector().SetFromVector(
            pv.valve_derivative(self._bank, v, self._cmd.Eval(context))
        )
