"""Replay a recorded rig run (``docs/rig.md``, "Replay").

``replay LOG`` rebuilds the run's ``summary.json``, ``trajectory.csv`` and
plots from the log alone: the recorded scenario, the logged commands and
what the rig sent, through the same trial runner and reports as the live run
(:mod:`softarm_drake.replaying`). A tracking run's log also holds its scene,
plan and scene check (the header), so the replay tracks the logged plan
with the same path source and geofence, and needs no scene file. ``--rerun`` feeds the logged measurements
through the controller Diagram instead (the recorded scenario's, or
``--scenario``'s) and compares the commands it computes with the logged
ones, by trial and sequence. ``--csv`` also writes every channel as CSV,
``--mcap FILE`` the run as a ROS 2 bag (:mod:`softarm_drake.replaying.bag`),
and ``--rerun-view`` shows it in Rerun and saves ``run.rrd``
(:mod:`softarm_drake.viz.rerun_view`).

Exit codes: 0 replayed (``--rerun``: the commands are identical), 1
``--rerun`` found differences, 2 bad input (no usable log, no tip
measurements, a scenario whose timeline does not match the log's).
"""

from __future__ import annotations

import dataclasses as dc
import sys
import time
from pathlib import Path

from softarm_drake import cli, runs
from softarm_drake.errors import EXIT_OK, InputError
from softarm_drake.io.outputs import atomic_output_dir, write_json
from softarm_drake.io.yamlfile import Tagged, load_yaml_text

EXIT_DIFFERENT = 1

EXAMPLES = """\
  python -m softarm_drake.replay out/simulate/run.lcmlog --out out/replay
  python -m softarm_drake.replay out/simulate/run.lcmlog --rerun              # same controller: identical?
  python -m softarm_drake.replay run.lcmlog --rerun --scenario my_new_gains.yaml --out out/regression
  python -m softarm_drake.replay run.lcmlog --csv                            # + csv/<CHANNEL>.csv
  python -m softarm_drake.replay run.lcmlog --mcap out/run.mcap              # a ROS 2 bag (Foxglove)
  python -m softarm_drake.replay run.lcmlog --rerun-view                     # watch it in Rerun (+ run.rrd)
"""

#: scenario fields the log's timeline depends on: a rerun scenario must keep them
TIMELINE_FIELDS = (
    ("controller.period_s", lambda s: s.controller.period_s),
    ("controller.offset_s", lambda s: s.controller.offset_s),
    ("simulation.log_period_s", lambda s: s.simulation.log_period_s),
    ("simulation.time_step_s", lambda s: s.simulation.time_step_s),
    ("task.trial_duration_s", lambda s: s.task.trial_duration_s),
    ("rig.gate_lead_s", lambda s: s.rig.gate_lead_s),
    ("rig.publish_delay_s", lambda s: s.rig.publish_delay_s),
    ("rig.channels", lambda s: dc.asdict(s.rig.channels)),
)


#: scenario keys a rerun does not depend on (not reported as differences)
IRRELEVANT_TO_A_RERUN = ("name", "description", "rig.lcm.", "task.trials", "meshcat.")


def build_parser():
    p = cli.parser(
        "replay",
        "Rebuild a recorded rig run's summary, trajectory and plots from its LCM log, or re-run the "
        "controller on the logged measurements and compare its commands with the logged ones.",
        EXAMPLES,
    )
    p.add_argument("log", type=Path, help="run log (run.lcmlog of simulate, rig_emulator or serial_bridge)")
    p.add_argument(
        "--rerun", action="store_true", help="compute the commands with the controller Diagram and compare"
    )
    cli.add_scenario(p, None, help="--rerun: the scenario whose controller to run (default: the logged one)")
    p.add_argument(
        "--tolerance",
        type=float,
        default=1e-6,
        metavar="PA",
        help="--rerun: a command differs when a set-point differs by more than this (Pa; default 1e-6)",
    )
    p.add_argument("--csv", action="store_true", help="also write each channel as csv/<CHANNEL>.csv")
    cli.add_lab_tools(p, images=False)
    cli.add_outputs(p, "out/replay")
    return p


def _flat(d, prefix=""):
    out = {}
    if isinstance(d, Tagged):  # a typed variant: which one it is, then its keys
        out[f"{prefix}!"] = d.tag
    if isinstance(d, dict):
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}{k}."))
    else:
        out[prefix[:-1]] = d
    return out


def scenario_differences(a, b) -> list[str]:
    """The keys where two scenarios differ (flattened YAML)."""
    from pydrake.common.yaml import yaml_dump_typed

    fa, fb = (_flat(load_yaml_text(yaml_dump_typed(s))) for s in (a, b))
    return sorted(
        k for k in set(fa) | set(fb) if fa.get(k) != fb.get(k) and not k.startswith(IRRELEVANT_TO_A_RERUN)
    )


def check_timeline(recorded, scenario, what: str) -> None:
    bad = [name for name, get in TIMELINE_FIELDS if get(recorded) != get(scenario)]
    if bad:
        raise InputError(
            f"{what} differs from the log's scenario in {', '.join(bad)}: the logged measurements "
            "belong to the log's timeline, so a rerun must keep it"
        )


def _warn(text: str) -> None:
    print(f"warning: {text}", file=sys.stderr)


def _knowledge(record, *, needed: bool):
    """The knowledge database the live run was seeded from (path or None)."""
    name = record.header.get("knowledge_file", "") or ""
    if not name:
        return None
    if Path(name).is_file():
        return Path(name)
    if needed:
        raise InputError(
            f"the run was seeded from the knowledge database {name}, which is not here; "
            "--rerun needs it (copy it there, or give a --scenario)"
        )
    _warn(f"the knowledge database the run was seeded from ({name}) is not here; the summary names it only")
    return None


@cli.command(build_parser)
def main(args) -> int:
    from softarm_drake.config.scenario import layer_scenario, load_scenario
    from softarm_drake.stations.log_record import load_record

    text = cli.scenario_text(args)
    cli.check_lab_tools(args)
    if (args.scenario is not None or text) and not args.rerun:
        raise InputError(
            "--scenario and --scenario-text apply with --rerun (a plain replay uses the logged scenario)"
        )
    if not args.tolerance >= 0:
        raise InputError(f"--tolerance must be >= 0 Pa, got {args.tolerance}")
    t0 = time.perf_counter()
    given = None
    if args.scenario is not None:
        given_file = cli.resolve_file("scenario", args.scenario)
        given = load_scenario(given_file, text)
    record = load_record(args.log, scenario=given)
    if given is None and text:  # the text layered over the logged scenario
        given = layer_scenario(record.scenario, text)
    for w in record.warnings:
        _warn(w)
    if record.header.get("process") != "simulate":
        _warn(
            f"{args.log} was written by {record.header.get('process')}: its scenario is that process's, "
            "not necessarily the controller's"
        )
    recorded = record.scenario
    scenario = recorded
    if given is not None:
        check_timeline(recorded, given, f"--scenario {args.scenario}" if args.scenario else "--scenario-text")
        changed = scenario_differences(recorded, given)
        if changed:
            shown = ", ".join(changed[:8]) + (f" and {len(changed) - 8} more" if len(changed) > 8 else "")
            _warn(f"--scenario differs from the log's scenario in: {shown}")
        scenario = given
    scenario = dc.replace(
        scenario, station="rig", task=dc.replace(scenario.task, trials=len(record.trials)), knowledge_file=""
    )
    if given is not None:  # its own knowledge_file, resolved as simulate does
        knowledge = None
        scenario = dc.replace(scenario, knowledge_file=given.knowledge_file)
    else:  # the one the live run was seeded from
        knowledge = _knowledge(record, needed=args.rerun)

    from softarm_drake.reaching.task import ReachingTask
    from softarm_drake.replaying.controller import LoggedCommands
    from softarm_drake.simulation.diagram import build_diagram, make_controller
    from softarm_drake.stations.log import MakeLogStation

    logged_file = Path(record.header.get("scenario_file") or str(record.path))
    scenario_file = cli.resolve_file("scenario", args.scenario) if args.scenario is not None else logged_file
    tracking = record.header.get("tracking")
    if tracking:  # a tracking run: its logged plan, its logged scene check
        from softarm_drake.planning.scene import scene_from_yaml
        from softarm_drake.tracking.task import TrackingTask

        if scenario.tracking is None:
            raise InputError(f"{args.log} is a tracking run: --scenario must have a tracking: section")
        bench_text = tracking.get("bench_scene_yaml") or ""
        bench = scene_from_yaml(bench_text, "the rig's scene in the run log") if bench_text else None
        task = TrackingTask(scenario, scenario_file, logged=tracking, bench=bench)
        scenario = task.scenario
    else:
        task = ReachingTask(scenario, scenario_file, knowledge=knowledge)
    station = MakeLogStation(scenario, record)
    controller = None
    if not args.rerun:
        c = scenario.controller
        controller = LoggedCommands(
            record=record,
            timeline=station.player.timeline,
            period_s=c.period_s,
            offset_s=c.offset_s,
            design_for=lambda target: make_controller(scenario, station).design_for(target),
        )
    ad = build_diagram(
        scenario,
        station=station,
        controller=controller,
        target_source=task.target_source(),
        safety=task.safety(),
    )
    run = runs.run_task(scenario, task, ad, quiet=args.quiet, desc="rerun" if args.rerun else "replay")

    report = None
    with atomic_output_dir(args.out) as out:
        summary = runs.write_run(
            out, scenario=scenario, scenario_file=scenario_file, task=task, run=run, ad=ad
        )
        if knowledge is None and record.header.get("knowledge_file") and summary.get("knowledge") is None:
            summary["knowledge"] = {"file": record.header["knowledge_file"], "available": False}
        summary["replay"] = {
            "log": str(args.log),
            "mode": "rerun" if args.rerun else "replay",
            "written_by": record.header.get("process"),
            "package_version": record.header.get("package_version"),
            "damage": record.damage or None,
            "warnings": record.warnings,
            "trials_replayed": len(run.trials),
            # control updates whose command the log lacks: their frames were shown as none
            "commands_missing_in_log": len(station.missing_commands),
        }
        if args.rerun:
            from softarm_drake.replaying.rerun import compare_commands, plot_commands

            played = record.trials[: len(run.trials)]
            report = compare_commands(played, station.computed, args.tolerance)
            if report["commands_compared"]:
                worst = report["worst"]["trial"] if not report["identical"] else played[-1].trial
                plot_commands(
                    out / "rerun_commands.png",
                    record.trial(worst),
                    station.computed,
                    station.player.timeline,
                )
                summary["plots"].append("rerun_commands.png")
            summary["rerun"] = report
        if args.csv:
            from softarm_drake.replaying.export import export_csv

            summary["csv"] = export_csv(record.contents, out / "csv")
        summary["lcm_log"] = None
        runs.write_lab_views(
            args, out, summary, scenario=scenario, task=task, run=run, t0_ns=0, contents=record.contents
        )
        summary["performance"] = runs.performance(run, t0)
        write_json(out / "summary.json", summary)
    runs.print_report(args.out, summary, task)
    cli.keep_rerun_open(args, args.out / "run.rrd" if summary.get("rerun_view") else None)
    if report is not None:
        from softarm_drake.replaying.rerun import report_lines

        for line in report_lines(report):
            print(line)
        if not report["identical"]:
            return EXIT_DIFFERENT
    fault = task.fault(run)
    if fault:
        print(f"note: the recorded run ended in a fault: {fault}", file=sys.stderr)
    return EXIT_OK


if __name__ == "__main__":
    cli.run(main)
