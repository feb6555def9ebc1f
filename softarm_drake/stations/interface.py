"""The station interface: the arm as the controller and the trial runner see
it, the same for the simulated station (:mod:`.sim`, ``MakeSimStation``), the
rig behind LCM (:mod:`.rig`, ``MakeRigStation``) and a run log played back
(:mod:`.log`, ``MakeLogStation``); each factory is named for what it builds.

As with the ``manipulation`` repository's ``MakeHardwareStation(...,
hardware=bool)`` (whose one name builds either), a station is a Diagram with a fixed set of exported ports
(:data:`STATION_INPUTS`, :data:`STATION_OUTPUTS`), so the controller Diagram
connects to it by name and never changes:

- input ``pressure_command`` (5, Pa): set-points for pea, b1, b2, b3, b4;
- outputs ``tip_measurement`` (3, m), ``tip_valid`` (1), ``tip_timestamp``
  (1, s): the camera; ``chamber_pressure`` (5, Pa): pressure readings.

Ground truth (what only a simulation knows: the true tip, the arm's
configuration, chamber and valve pressures) is never a port. Each station
returns it per trial from :meth:`Station.end_trial` as a :class:`GroundTruth`,
the simulated one from loggers inside it, the rig from its telemetry.

**A trial is a Simulator run.** Everything a trial starts from is in the
Context: the simulated arm and valves home in their initialization events
(:class:`~softarm_drake.arm.plant.Homing`), and the systems that play or
talk to a numbered trial (the rig link, the log player, the logged
commands) read its index from a :class:`TrialIndex` parameter, 1 in a new
Context. So ``Simulator(diagram).Initialize(); AdvanceTo(T)`` runs trial 1
on any station; :meth:`Station.set_trial` (through
:meth:`softarm_drake.simulation.diagram.ArmDiagram.set_trial`) picks another.
"""

from __future__ import annotations

import abc
import dataclasses as dc

import numpy as np
from pydrake.systems.framework import BasicVector, NumericParameterIndex

from softarm_drake.signals import ALL_TRUTH


class TrialIndex:
    """The trial (1, 2, ...) a system plays: a numeric parameter of its
    Context, 1 by default. Outputs that show it depend on :attr:`ticket`."""

    def __init__(self, system):
        self._index = system.DeclareNumericParameter(BasicVector([1.0]))
        self.ticket = system.numeric_parameter_ticket(NumericParameterIndex(self._index))

    def get(self, context) -> int:
        return int(context.get_numeric_parameter(self._index).GetAtIndex(0))

    def set(self, context, trial: int) -> None:
        if int(trial) < 1:
            raise ValueError(f"trials are numbered from 1, got {trial}")
        context.get_mutable_numeric_parameter(self._index).SetAtIndex(0, float(int(trial)))


def subsystems(system) -> list:
    """``system`` and every system inside it, Diagrams opened recursively."""
    found, stack = [], [system]
    while stack:
        s = stack.pop()
        found.append(s)
        if hasattr(s, "GetSystems"):
            stack.extend(s.GetSystems())
    return found


def trial_indexed(system) -> list:
    """Every LeafSystem inside ``system`` (itself included) that has a
    :class:`TrialIndex` (as its ``trial_index`` attribute)."""
    return [s for s in subsystems(system) if isinstance(getattr(s, "trial_index", None), TrialIndex)]


@dc.dataclass
class GroundTruth:
    """One trial's ground truth on the log grid ``t`` (n,): per signal of
    :data:`~softarm_drake.signals.ALL_TRUTH` an (n, size) array (NaN where a
    sample never arrived; the body clearance NaN where no scene is held),
    and where it came from (``simulation``, ``emulator`` or ``none``)."""

    t: np.ndarray
    signals: dict[str, np.ndarray]
    source: str

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    @classmethod
    def from_telemetry(cls, log_times, statuses, truths, t_end: float) -> GroundTruth:
        """A rig trial's ground truth from its status and emulator-truth
        messages up to ``t_end`` (each in sequence order), on the log grid
        (:func:`~softarm_drake.rig.telemetry.ground_truth_on`)."""
        from softarm_drake.rig import telemetry

        grid = np.array(log_times, dtype=float)
        signals, source = telemetry.ground_truth_on(grid, statuses, truths, t_end)
        return cls(grid, signals, source)

    @classmethod
    def missing(cls, t) -> GroundTruth:
        """No ground truth (a real rig): every signal NaN."""
        t = np.asarray(t, dtype=float)
        return cls(t, {s.name: np.full((len(t), s.size), np.nan) for s in ALL_TRUTH}, "none")


class Station(abc.ABC):
    """A built station: its Diagram (exported ports as above) and the trial
    hooks the runner (:func:`softarm_drake.simulation.trials.run_trials`) calls.

    Attributes:
        diagram: the station Diagram (named ``station``).
        model: the :class:`~softarm_drake.arm.params.ArmModel` the controller
            designs with (for the rig: the scenario's model of the real arm).
        kind: ``sim``, ``rig`` or ``log``.
        faults_mid_trial: can a fault come while a trial runs (a lost rig
            link)? The runner then watches :meth:`trial_fault` at every
            step and ends the trial when it is non-empty.
    """

    kind: str = ""
    faults_mid_trial: bool = False

    def __init__(self, diagram, model):
        self.diagram = diagram
        self.model = model

    def set_trial(self, root_context, trial: int) -> None:  # noqa: B027 (optional hook)
        """Before ``Simulator.Initialize()``: check that ``trial`` can run
        (a rig whose link is down, a log without that trial raise). The
        trial index itself is a parameter (:class:`TrialIndex`), set by
        :meth:`~softarm_drake.simulation.diagram.ArmDiagram.set_trial`."""

    @abc.abstractmethod
    def end_trial(self, root_context, trial: int, t_end: float, log_times) -> GroundTruth:
        """After the trial: its ground truth on the controller's log grid."""

    @abc.abstractmethod
    def truth_so_far(self, root_context, trial: int, t_now: float, log_times):
        """While the trial runs: a function of no arguments that gives its
        :class:`GroundTruth` up to ``t_now`` on the controller's log grid
        so far, as :meth:`end_trial` will give those rows (a long run's
        checkpoint: :func:`~softarm_drake.simulation.trials.run_trials`'s
        ``checkpoint``). What it needs is taken now, inside the step,
        without ending the trial or waiting for anything; the function
        assembles it and may run on another thread (the rig's telemetry of a
        long trial takes tens of ms to assemble, and the rig waits for the
        next command meanwhile)."""

    def fault(self, root_context) -> str:
        """Why the station is unusable ('' = it is fine); the runner stops
        after this trial."""
        return ""

    def trial_fault(self, root_context) -> str:
        """A fault that ends the running trial now ('' = none; only asked
        where :attr:`faults_mid_trial`): the rig's once the link has vented."""
        return ""

    def trial_outcome(  # noqa: B027 (optional hook)
        self, root_context, trial: int, t_end: float, vented: bool, reason: str, note: str = ""
    ) -> None:
        """After the trial's result is known: whether the controller vented
        (or the station faulted) and why ('' = it did not), and ``note``: a
        line the operator should see (e.g. the learning supervisor's verdict)."""

    def trial_link(self, trial: int) -> dict | None:
        """After ``end_trial``: the link's figures of the trial (the rig:
        the worst command latency), or None (the simulation has no link)."""
        return None

    def finish(self, root_context) -> None:  # noqa: B027 (optional hook)
        """After the last trial (or a fault)."""

    def realtime_rate(self, requested: float) -> float:
        """The real-time rate the simulator must keep (a real rig: 1)."""
        return requested

    @property
    def cameras(self) -> list | None:
        """The rendered cameras' calibrations (None: no rendered camera here)."""
        return None

    def camera_diagnostics(self, root_context, trial: int) -> dict | None:
        """After ``end_trial``: what the station's camera did in the trial
        (a tracker's outcome counts, records and kept images), or None."""
        return None

    def summary(self, trials) -> dict | None:
        """Station figures for ``summary.json`` (None for the simulation)."""
        return None
