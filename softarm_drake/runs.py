"""What every run of the arm Diagram does around the trial runner, for the
commands that run it (``simulate``, ``replay``): the progress bar, the
summary and files a run writes, and the lines it prints. One place, so a
replayed run's outputs are the live run's, key for key."""

from __future__ import annotations

import time

from softarm_drake import cli


def run_task(
    scenario,
    task,
    ad,
    *,
    quiet: bool,
    meshcat=None,
    desc: str | None = None,
    view=None,
    stop=None,
    checkpoint=None,
    checkpoint_period_s: float = 15.0,
):
    """:func:`~softarm_drake.simulation.trials.run_trials` with the task's
    hooks and a progress bar in simulated seconds; returns the RunResult.
    ``view``: a live view (:class:`~softarm_drake.viz.rerun_view.LiveView`)
    fed from the Diagram's logs as the run goes on (its ``tick`` is the
    Diagram's observer, :func:`~softarm_drake.simulation.diagram.build_diagram`).
    ``stop``, ``checkpoint``, ``checkpoint_period_s``: as
    :func:`~softarm_drake.simulation.trials.run_trials`'s."""
    from softarm_drake.simulation.trials import run_trials

    total = scenario.task.trials * scenario.task.trial_duration_s
    with cli.progress(total=total, unit="s", desc=desc or task.name, quiet=quiet) as bar:
        done = {"s": 0.0, "run_s": 0.0}

        def progress(trial, t, root):
            bar.n = round(done["s"] + t, 1)
            bar.set_postfix_str(task.progress_note(ad, trial, root), refresh=False)
            bar.refresh()

        def before_trial(trial, root):
            if view is not None:
                view.begin_trial(trial, done["run_s"], root)
            task.before_trial(ad, trial, root)

        def collect(root):
            if view is not None:
                view.finish_trial(root)
            return task.collect(ad, root)

        def on_trial(result):
            # a trial that ends the run (a stop asked for, a lost station) leaves the bar
            # where it ended; one a target source ended early moves it to the next trial's start
            done["s"] += result.duration_s if result.ends_run else scenario.task.trial_duration_s
            done["run_s"] += result.duration_s
            bar.n = round(done["s"], 1)
            bar.refresh()
            if view is not None:
                view.end_trial(result)
            task.on_trial(result, meshcat)

        return run_trials(
            ad,
            scenario,
            on_trial=on_trial,
            before_trial=before_trial,
            collect=collect,
            progress=None if quiet else progress,
            stop=stop,
            checkpoint=checkpoint,
            checkpoint_period_s=checkpoint_period_s,
        )


def write_lab_views(
    args, out, summary: dict, *, scenario, task, run, t0_ns, contents=None, session=None, images=()
):
    """``--mcap`` and ``--rerun-view`` of a finished run into ``summary``
    (``mcap``, ``rerun_view``): the bag at ``args.mcap``; the Rerun recording
    (``session``: the live one, else one made now from the run) as
    ``out/run.rrd``. ``contents``: the run's LCM log, whose header gives the
    run's start (else ``t0_ns``) and channel suffix."""
    summary["mcap"] = summary["rerun_view"] = None
    offline = args.rerun_view is not None and session is None
    if args.mcap is not None or offline:  # the run's signals, for the bag or a recording made now
        from softarm_drake.replaying.bag import run_cameras, write_bag
        from softarm_drake.viz import run_signals as rs

        suffix = ""
        if contents is not None:
            t0_ns = int(contents.header.get("started_wall_utime", t0_ns // 1000)) * 1000
            suffix = contents.header.get("channel_suffix", "")
        signals = rs.from_run(run, t0_ns)
        if contents is not None:
            signals = rs.with_lcm(signals, contents, scenario, suffix)
        rec = task.static_scene()
        cameras = run_cameras(scenario)
        if args.mcap is not None:
            summary["mcap"] = write_bag(
                args.mcap,
                scenario=scenario,
                signals=signals,
                contents=contents,
                suffix=suffix,
                scene=rec.get("scene"),
                planned=rec.get("planned"),
                cameras=cameras,
                images=images,
            )
        if offline:
            session = cli.start_rerun(args, f"{task.name}: {scenario.name}")
            session.scene(rec.get("scene"), rec.get("planned"), cameras)
            session.run_signals(signals, scenario.arm)
    if session is not None:
        summary["rerun_view"] = session.close(out / "run.rrd")


def write_run(out, *, scenario, scenario_file, task, run, ad, record=None) -> dict:
    """Write the run's files into ``out`` (the task's, the Diagram's graph,
    an optional ``record`` HTML path) and return the summary (everything
    but ``lcm_log`` and ``performance``, which the command adds)."""
    from pydrake.common.yaml import yaml_dump_typed

    from softarm_drake.viz.graphviz import write_diagram_graph

    graph = write_diagram_graph(ad.diagram, out)
    # the scenario as run (the file with any --scenario-text and option layered over it)
    (out / "scenario.yaml").write_text(yaml_dump_typed(scenario))
    summary = {
        "scenario": scenario.name,
        "scenario_file": str(scenario_file),
        "scenario_yaml": "scenario.yaml",
        "station": scenario.station,
        "seed": scenario.simulation.seed,
        "time_step_s": scenario.simulation.time_step_s,
        "ground_truth": run.trials[0].truth_source if run.trials else "none",
    }
    summary.update(task.write(out, run, ad))
    from softarm_drake.simulation.camera_report import write_camera_report

    summary["camera"], camera_plots = write_camera_report(out, run.trials, ad.station, scenario.camera.kind)
    summary["plots"] = [*summary["plots"], *camera_plots]
    summary["diagram"] = graph
    summary["recording"] = None
    if record is not None:
        from softarm_drake.viz.meshcat_viz import record_html

        rec = task.recording(run)
        size = record_html(
            scenario.arm,
            rec["segments"],
            record,
            target=rec.get("target"),
            scene=rec.get("scene"),
            planned=rec.get("planned"),
            cameras=ad.station.cameras,
        )
        summary["recording"] = {
            "file": str(record),
            "bytes": size,
            **({"trials": rec["trials"]} if "trials" in rec else {}),
        }
    summary["rig"] = ad.station.summary(run.trials)
    return summary


def performance(run, t0: float) -> dict:
    """Simulated and wall time of ``run`` (the command started at ``t0``)."""
    return {
        "simulated_time_s": run.simulated_time_s,
        "simulation_wall_time_s": run.wall_time_s,
        "realtime_factor": run.simulated_time_s / max(run.wall_time_s, 1e-9),
        "command_wall_time_s": time.perf_counter() - t0,
    }


def print_report(out_label, summary: dict, task) -> None:
    """What a run prints after writing ``summary``."""
    graph = summary["diagram"]
    files = ", ".join(
        ["summary.json", *summary["plots"], "diagram.dot"] + (["diagram.svg"] if graph["svg"] else [])
    )
    print(f"wrote {out_label}/: {files}")
    if graph["note"]:
        print(f"note: {graph['note']}")
    rec = summary["recording"]
    if rec:
        print(f"wrote recording {rec['file']} ({rec['bytes'] / 1e6:.1f} MB)")
    for line in task.report(summary):
        print(line)
    perf = summary["performance"]
    print(
        f"simulated {perf['simulated_time_s']:.0f} s in {perf['simulation_wall_time_s']:.1f} s "
        f"({perf['realtime_factor']:.0f}x real time)"
    )
