"""What the trial runner reads of a controller besides its ports
(``docs/architecture.md``).

Every controller is a LeafSystem with the ports of
:data:`softarm_drake.signals.CONTROLLER_INPUTS` / ``CONTROLLER_OUTPUTS``
and, for the runner and the reports, the methods of :class:`Controller`.
All of them read the controller's Context, never Python attributes changed
by its events.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from softarm_drake.controllers.output_stage import FeedbackState


@runtime_checkable
class Controller(Protocol):
    """The controller interface of the trial runner
    (:func:`softarm_drake.simulation.trials.run_trials`)."""

    @property
    def steps_per_trial(self) -> int:
        """Control updates per trial (the learning memory's length; 0: none)."""

    def feedback_state(self, context) -> FeedbackState:
        """The output stage's state: vented flag and reason, per axis or one."""

    def memory(self, context) -> np.ndarray:
        """The learning memory (N, 3) in ``context`` ((0, 3): none)."""

    def set_memory(self, context, memory, learned: int = 1) -> None:
        """Seed the learning memory in ``context`` (e.g. from the knowledge database)."""

    def records(self, context) -> np.ndarray:
        """The trial's per-update errors and outputs (N, 6) ((0, 6): none)."""

    def design_for(self, target):
        """The learning design for ``target``; its ``contraction`` (3,) is reported (NaN: none)."""

    def learning_report(self, context) -> dict | None:
        """The learning supervisor's report of the trial (None: no learning)."""
