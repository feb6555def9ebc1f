"""A run log read back as the controller side saw the run: the scenario it
recorded, and per trial the commands, frames, rig statuses, emulator truth
and controller statuses, deduplicated by the same rules as the live link
(:class:`~softarm_drake.stations.rig.RigLink`).

Any process's log will do (``simulate`` with ``station: rig``,
``rig_emulator``, ``serial_bridge``): on the bus each hears the others. What
a replay needs and a log may lack is refused with a message naming it
(:class:`~softarm_drake.errors.InputError`): the recorded scenario, a
control-test run, tip measurements.
"""

from __future__ import annotations

import dataclasses as dc
from pathlib import Path

import numpy as np

from softarm_drake import __version__
from softarm_drake.config.scenario import Scenario, scenario_from_text
from softarm_drake.errors import InputError
from softarm_drake.rig import messages as m
from softarm_drake.rig.runlog import FORMAT, HEADER_CHANNEL, LogContents, read_log


@dc.dataclass
class TrialLog:
    """One trial's messages, as the controller side kept them."""

    trial: int
    #: valve commands (PRESSURE or VENT) by sequence: the first of each (a resend is the same message)
    commands: dict[int, object] = dc.field(default_factory=dict)
    #: log position of each command (its order among the trial's messages)
    command_index: dict[int, int] = dc.field(default_factory=dict)
    end_s: float | None = None  # END_TRIAL's trial time: the trial's length
    #: frames kept (newer than every earlier one of the trial), by sequence
    frames: dict[int, object] = dc.field(default_factory=dict)
    frame_received_utime: dict[int, int] = dc.field(default_factory=dict)
    tip_messages: int = 0
    tip_duplicates: int = 0
    #: rig statuses by sequence, and the log position each arrived at
    statuses: dict[int, object] = dc.field(default_factory=dict)
    status_index: dict[int, int] = dc.field(default_factory=dict)
    truths: dict[int, object] = dc.field(default_factory=dict)
    controller_statuses: list = dc.field(default_factory=list)  # periodic (link state), in order
    outcome: object = None  # the final controller status (the trial's outcome)

    @property
    def complete(self) -> bool:
        """Ended (END_TRIAL sent) with its outcome recorded."""
        return self.end_s is not None and self.outcome is not None

    def link_fault(self) -> str:
        """The link fault the controller side latched in this trial ('' = none)."""
        if self.outcome is not None and self.outcome.state == m.STATE_FAULT:
            return m.split_outcome(self.outcome.reason)[0]
        return next((s.reason for s in self.controller_statuses if s.state == m.STATE_FAULT and s.reason), "")

    def sorted_statuses(self) -> list:
        return [self.statuses[k] for k in sorted(self.statuses)]

    def sorted_truths(self) -> list:
        return [self.truths[k] for k in sorted(self.truths)]

    def status_before_command(self, sequence: int):
        """The newest rig status that had arrived before command ``sequence``
        went out (what the gate before it took; None if none)."""
        limit = self.command_index.get(sequence)
        if limit is None:
            return None
        seen = [k for k, i in self.status_index.items() if i < limit]
        return self.statuses[max(seen)] if seen else None


@dc.dataclass
class RunRecord:
    """A run log, ready to replay."""

    path: Path
    header: dict
    scenario: Scenario
    trials: list[TrialLog]
    damage: str
    warnings: list[str]
    other_runs: int  # further runs in the log after the one replayed (an emulator serves several)
    contents: LogContents  # every event read

    def trial(self, k: int) -> TrialLog:
        return self.trials[k - 1]

    def latencies_ms(self) -> np.ndarray:
        """Frame received -> the command answering it sent (ms), from the
        log's receive stamps and the commands' own send stamps."""
        out = []
        for tr in self.trials:
            for cmd in tr.commands.values():
                got = tr.frame_received_utime.get(cmd.sequence - 1)
                if got is not None:
                    out.append((cmd.wall_utime - got) * 1e-3)
        return np.asarray(out, dtype=float)


def load_record(path, *, scenario: Scenario | None = None) -> RunRecord:
    """Read ``path`` (a run log) for replay. ``scenario``: use this instead of
    the recorded one (it must name the same channels to find the messages)."""
    contents = read_log(path)
    warnings = []
    if contents.damage:
        warnings.append(f"{contents.path}: {contents.damage}; replaying what comes before it")
    header = contents.header
    if not header or header.get("format") != FORMAT:
        raise InputError(
            f"{contents.path}: no softarm_drake run-log header (first event on {HEADER_CHANNEL}); "
            "replay needs a log written by simulate, rig_emulator or serial_bridge"
        )
    if header.get("package_version") != __version__:
        warnings.append(
            f"{contents.path}: written by softarm_drake {header.get('package_version')}, "
            f"replayed by {__version__}; message meanings may differ"
        )
    if "scenario_yaml" not in header:
        raise InputError(f"{contents.path}: the header records no scenario")
    recorded = scenario_from_text(header["scenario_yaml"], f"{contents.path} (recorded scenario)")
    use = scenario or recorded
    if use.tracking is not None and "tracking" not in header:
        raise InputError(
            f"{contents.path}: a tracking scenario, but the log holds no plan (written by "
            f"{header.get('process')}); replay the controller's log (simulate's run.lcmlog)"
        )
    trials, other_runs, undecodable = _split(contents, use, header.get("channel_suffix", ""))
    if undecodable:
        warnings.append(
            f"{contents.path}: {len(undecodable)} message(s) on the rig's channels do not decode (corrupt), "
            f"the first at event {undecodable[0]} of {len(contents.events)}; they are left out"
        )
    n_tips = sum(tr.tip_messages for tr in trials)
    if not trials:
        raise InputError(f"{contents.path}: no trial in the log (no valve command with sequence 0)")
    if n_tips == 0:
        raise InputError(
            f"{contents.path}: no tip measurements (channel {use.rig.channels.tip_measurement}"
            f"{header.get('channel_suffix', '')}); nothing to replay"
        )
    incomplete = [tr for tr in trials if not tr.complete]
    if incomplete:
        cut = incomplete[0]
        trials = trials[: cut.trial - 1]
        if not trials:
            raise InputError(
                f"{contents.path}: no complete trial to replay (trial 1 has no END_TRIAL and outcome: "
                f"{contents.damage or 'the run was cut short'})"
            )
        warnings.append(
            f"{contents.path}: trial {cut.trial} is incomplete (the log ends before its END_TRIAL and "
            f"outcome); replaying trial(s) 1-{cut.trial - 1}"
        )
    if other_runs:
        warnings.append(
            f"{contents.path}: the log holds {other_runs} more run(s) after the first; replaying the first"
        )
    return RunRecord(contents.path, header, recorded, trials, contents.damage, warnings, other_runs, contents)


#: what each rig channel carries: role -> LCM type
ROLE_TYPES = {
    "command": m.valve_command_t,
    "tip": m.tip_measurement_t,
    "status": m.status_t,
    "truth": m.emulator_truth_t,
    "controller": m.status_t,
}


def channel_roles(scenario: Scenario, suffix: str = "") -> dict[str, str]:
    """{channel name on the bus: role} of the rig's channels (roles of
    :data:`ROLE_TYPES`; ``suffix``: the log's channel suffix)."""
    ch = scenario.rig.channels
    return {
        ch.valve_command + suffix: "command",
        ch.tip_measurement + suffix: "tip",
        ch.rig_status + suffix: "status",
        ch.emulator_truth + suffix: "truth",
        ch.controller_status + suffix: "controller",
    }


def _split(contents: LogContents, scenario: Scenario, suffix: str) -> tuple[list[TrialLog], int, list]:
    """The first run's trials (a run starts at trial 1's first command), the
    number of runs after it, and the events of our channels that do not
    decode (their index in the log)."""
    names = channel_roles(scenario, suffix)
    kinds = ROLE_TYPES
    trials: dict[int, TrialLog] = {}
    runs = 0
    undecodable = []
    for index, event in enumerate(contents.events):
        kind = names.get(event.channel)
        if kind is None:
            continue
        msg = m.decode(kinds[kind], event.data)
        if msg is None or m.malformed(msg):
            undecodable.append(index)  # corrupt (or another type): the live side drops it too
            continue
        if kind == "command":
            if msg.mode == m.MODE_SHUTDOWN or msg.trial < 1:
                continue
            if msg.sequence == 0 and msg.mode in (m.MODE_PRESSURE, m.MODE_VENT):
                tr = trials.get(msg.trial)
                if msg.trial == 1 and tr is not None and tr.complete:
                    runs += 1  # a new run begins
                if runs:
                    continue
                if tr is None or tr.complete:
                    trials[msg.trial] = TrialLog(msg.trial)  # a trial's start: what came before is not its
        if runs:
            continue
        tr = trials.get(msg.trial)
        if tr is None:
            continue
        if kind == "command":
            if msg.mode == m.MODE_END_TRIAL:
                tr.end_s = tr.end_s if tr.end_s is not None else msg.utime * 1e-6
            elif msg.mode in (m.MODE_PRESSURE, m.MODE_VENT) and msg.sequence not in tr.commands:
                tr.commands[msg.sequence] = msg
                tr.command_index[msg.sequence] = index
        elif kind == "tip":
            tr.tip_messages += 1
            if tr.frames and msg.sequence <= max(tr.frames):
                tr.tip_duplicates += 1
            else:
                tr.frames[msg.sequence] = msg
                tr.frame_received_utime[msg.sequence] = event.utime
        elif kind == "status":
            if msg.sequence not in tr.statuses:
                tr.statuses[msg.sequence] = msg
                tr.status_index[msg.sequence] = index
        elif kind == "truth":
            tr.truths.setdefault(msg.sequence, msg)
        elif msg.final:
            tr.outcome = tr.outcome or msg
        else:
            tr.controller_statuses.append(msg)
    ordered = [trials[k] for k in sorted(trials)]
    # the trials of a run are 1, 2, ...: stop at a gap
    run = []
    for k, tr in enumerate(ordered, start=1):
        if tr.trial != k:
            break
        run.append(tr)
    return run, runs, undecodable
