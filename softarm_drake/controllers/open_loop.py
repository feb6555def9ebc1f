"""What the trial runner reads of a controller, for controllers that do not
learn or feed back (a command schedule, logged commands played back)."""

from __future__ import annotations

import types

import numpy as np

from softarm_drake.controllers import output_stage as stage


class OpenLoopController:
    """Mixin for a LeafSystem with the controllers' ports whose commands do
    not depend on the measurements: no learning memory, no records, never
    vents by itself (the station's own watchdogs still do)."""

    def feedback_state(self, context) -> stage.FeedbackState:
        return stage.FeedbackState.initial(1)

    def memory(self, context) -> np.ndarray:
        return np.zeros((0, 3))

    def records(self, context) -> np.ndarray:
        return np.zeros((0, 6))

    @property
    def steps_per_trial(self) -> int:
        return 0

    def set_memory(self, context, memory, learned: int = 1) -> None:
        """Nothing to seed: the commands are given."""

    def learning_report(self, context) -> dict | None:
        """No learning, no supervisor."""
        return None

    def design_for(self, target):
        """No learning, so no contraction to report (NaN)."""
        return types.SimpleNamespace(contraction=np.array([np.nan]))
