"""A settable target for the controller (the control test's fixed target)."""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem, NumericParameterIndex


class TargetSource(LeafSystem):
    """Outputs a constant tip target, settable per context.

    .. pydrake_system::

        name: TargetSource
        output_ports:
        - target

    - ``target`` (3, m): the desired tip position in frame A.
    """

    def __init__(self, *, target_m):
        super().__init__()
        target = np.asarray(target_m, dtype=float)
        if target.shape != (3,):
            raise ValueError(f"target must be 3 numbers, got {target_m!r}")
        self._param = self.DeclareNumericParameter(BasicVector(target))
        self.DeclareVectorOutputPort(
            "target",
            3,
            lambda c, o: o.SetFromVector(c.get_numeric_parameter(0).get_value()),
            {self.numeric_parameter_ticket(NumericParameterIndex(0))},
        )

    def set_target(self, context, target_m) -> None:
        context.get_mutable_numeric_parameter(0).SetFromVector(np.asarray(target_m, dtype=float))
