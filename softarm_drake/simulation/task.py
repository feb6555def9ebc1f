"""What a kind of run adds to the shared Diagram and trial runner.

``python -m softarm_drake.simulate`` runs every scenario the same way: build
the Diagram (:func:`~softarm_drake.simulation.diagram.build_diagram`), run it
with :func:`~softarm_drake.simulation.trials.run_trials`, write the outputs.
A :class:`Task` says what differs: the control test (repeated reaching,
:mod:`softarm_drake.reaching`) keeps a fixed target; tracking
(:mod:`softarm_drake.tracking`) plans first and feeds waypoints.
"""

from __future__ import annotations

from pathlib import Path

from softarm_drake.config.scenario import Scenario


class Task:
    """One kind of run. Subclasses set :attr:`name` and :attr:`options` and
    override what they need; the defaults add nothing.

    Attributes:
        name: shown in progress bars and messages ("control test", "tracking").
        options: the ``simulate`` options (argparse dest names) that apply to
            this kind of run beyond the common ones; any other given option is
            refused with exit 2 naming it.
        scenario: the scenario the Diagram is built from (e.g. with the
            task's start and target).
    """

    name = "run"
    options: tuple[str, ...] = ()

    def __init__(self, scenario: Scenario, scenario_file: Path):
        self.scenario = scenario
        self.scenario_file = Path(scenario_file)

    # --- building ------------------------------------------------------------------
    def target_source(self):
        """The controller's target system (None: a fixed target at task.target_m)."""
        return None

    def scene_setup(self):
        """``f(builder, scene_graph, arm_geometry)`` adding geometry (or None)."""
        return None

    def safety(self):
        """A safety system between controller and station (None: none;
        tracking: the geofence), as ``build_diagram(safety=...)`` takes it."""
        return None

    def log_header(self) -> dict:
        """What a rig run's LCM log header keeps of the task (so that a
        replay needs no other file)."""
        return {}

    def draw(self, meshcat) -> None:
        """Static things for a live Meshcat (targets, obstacles, paths)."""

    def static_scene(self) -> dict:
        """What a run's views show that does not move: optional ``scene``
        (obstacles) and ``planned`` (path (n, 3)), for the MCAP file and Rerun."""
        return {}

    # --- running -------------------------------------------------------------------
    def before_trial(self, ad, trial: int, root_context) -> None:
        """Before each trial's ``Initialize`` (e.g. seed the learning memory)."""

    def collect(self, ad, root_context) -> dict:
        """Task-specific logs after each trial (kept in ``TrialResult.extra``)."""
        return {}

    def progress_note(self, ad, trial: int, root_context) -> str:
        """A few words for the progress bar."""
        return f"trial {trial}/{self.scenario.task.trials}"

    def on_trial(self, result, meshcat) -> None:
        """After each trial (e.g. a tip trail in a live Meshcat)."""

    # --- reporting -----------------------------------------------------------------
    def recording(self, run) -> dict:
        """What ``--record`` replays: ``segments`` [(label, t, configuration,
        tip)] and optional ``target``, ``scene``, ``planned``."""
        raise NotImplementedError

    def write(self, out: Path, run, ad) -> dict:
        """Write the task's files into ``out``; returns its part of the summary
        (including ``plots``: the files it drew)."""
        raise NotImplementedError

    def report(self, summary: dict) -> list[str]:
        """Lines printed after the run."""
        return []

    def fault(self, run) -> str:
        """Why the run ended in a fault ('' = it did not): exit code 3."""
        return ""
