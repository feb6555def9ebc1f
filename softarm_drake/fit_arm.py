"""Fit the arm model to a real arm (``docs/model_fit.md``).

python -m softarm_drake.fit_arm experiment [--scenario FILE|NAME] [--out DIR] [--seed N] [--resume]
python -m softarm_drake.fit_arm fit --data excitation.csv [--scenario FILE|NAME] [--initial FILE|NAME]
                                      [--[no-]hysteresis] [--[no-]correction] [--fit-also NAME,...]
                                      [--hold NAME,...] [--holdout 0.3] [--tip-sigma 0.0005]
                                      [--max-evaluations 200] [--workers N] [--out DIR]
"""

import copy
import dataclasses as dc
import math
import os
import shutil
import sys
import time
from pathlib import Path

from softarm_drake import cli
from softarm_drake.errors import EXIT_FAULT, EXIT_NO_SOLUTION, EXIT_OK, InputError
from softarm_drake.io.outputs import BackgroundWriter, atomic_output_dir, sweep_stale, write_json

EXAMPLES = """\
  python -m softarm_drake.fit_arm experiment --out out/excitation            # on the simulated station
  python -m softarm_drake.rig_emulator --scenario my_arm.yaml &                  # (or a real rig)
  python -m softarm_drake.fit_arm experiment --scenario rig --out out/excitation
  python -m softarm_drake.fit_arm experiment --scenario rig --out out/excitation --resume  # after Ctrl-C
  python -m softarm_drake.fit_arm fit --data out/excitation/excitation.csv --out out/fit
  python -m softarm_drake.simulate --scenario my_fitted.yaml  # it says arm_file: out/fit/arm_fitted.yaml
"""


def build_parser():
    p = cli.parser("fit_arm", __doc__.split("\n")[0], EXAMPLES)
    sub = p.add_subparsers(dest="command", required=True)
    e = sub.add_parser(
        "experiment",
        help="run the excitation through the scenario's station and record it",
        epilog=p.epilog,
        formatter_class=p.formatter_class,
    )
    cli.add_scenario(e, "paper_control_test", help="the station to excite (station: sim or rig)")
    e.add_argument("--seed", type=int, default=0, help="seed of the combined-move section")
    e.add_argument(
        "--resume",
        action="store_true",
        help="finish an interrupted experiment (Ctrl-C, SIGTERM, a lost rig link: what it recorded is "
        "kept in OUT.partial/; kill -9 or a crash: its last checkpoint, see --checkpoint-every) from the "
        "step it stopped at, after a settle of its own",
    )
    e.add_argument(
        "--checkpoint-every",
        type=float,
        default=CHECKPOINT_PERIOD_S,
        metavar="S",
        help=f"save what the experiment has recorded to OUT.partial/ every S seconds of its time, so that "
        f"kill -9, a crash or a power cut loses at most S s and the hold then running (default "
        f"{CHECKPOINT_PERIOD_S:g}; 0: never, for a disk too slow to write a checkpoint within the "
        "rig's step)",
    )
    cli.add_lcm_url(e)
    cli.add_lcm_log(e)
    cli.add_outputs(e, "out/excitation")
    f = sub.add_parser("fit", help="fit the arm parameters to an excitation record")
    f.add_argument("--data", type=Path, required=True, help="excitation CSV (t_s, cmd_*, tip_*[, chamber_*])")
    cli.add_scenario(f, "paper_control_test", help="valves, limits and time step of the rig that recorded it")
    cli.add_scenario(
        f, None, flag="--initial", help="scenario whose arm starts the fit (default: --scenario's)"
    )
    for dest, part, on, off in (
        (
            "hysteresis",
            "hysteresis",
            "always fit the hysteresis loop's width (default: keep it only if the held-out error says so)",
            "never fit a hysteresis (the model without one)",
        ),
        (
            "mode_scaling",
            "mode-scaling",
            "always fit how the bending modes' inertia and damping grow with the arm's length "
            "(default: only where the model misses the held-out data beyond the noise, and kept only if "
            "the held-out error says so)",
            "never fit a mode scaling (modes of constant inertia and damping)",
        ),
        (
            "nonlinear_elasticity",
            "nonlinear-elasticity",
            "always fit the nonlinear elasticity: a power-law PEA spring and segments that stiffen with "
            "their pressure (default: only where the model misses the held-out data beyond the noise, and "
            "kept only if the held-out error says so)",
            "never fit a nonlinear elasticity (a linear-plus-cubic PEA spring, stiffness independent "
            "of pressure)",
        ),
        (
            "actuation_onset",
            "actuation-onset",
            "always fit the PEA's actuation onset, a pressure below which the PEAs do not extend at all "
            "(default: never; --actuation-onset-auto fits it where the fold asks)",
            "never fit an actuation onset (the default: the fold preload alone sets where the PEAs extend)",
        ),
        (
            "fit_valves",
            "fit-valves",
            "fit each channel's valve dead zone, DAC resolution and lags (default: when the record has "
            "chamber pressures)",
            "keep the scenario's valves",
        ),
        (
            "correction",
            "correction",
            "always fit a learnt tip correction on top of the physics (default: only where the physics "
            "misses the held-out data beyond the noise, and kept only if the held-out error says so)",
            "never fit a learnt correction (the physical model alone)",
        ),
    ):  # each optional part: forced, forbidden, or (default) chosen from the data
        g = f.add_mutually_exclusive_group()
        g.add_argument(f"--{part}", dest=dest, action="store_const", const=True, help=on)
        g.add_argument(f"--no-{part}", dest=dest, action="store_const", const=False, help=off)
        if dest == "actuation_onset":  # not chosen from the data by default (docs/model_fit.md)
            g.add_argument(
                "--actuation-onset-auto",
                dest=dest,
                action="store_const",
                const=None,
                help="fit the actuation onset only where the model misses settled holds at the fold far "
                "beyond the others, and keep it only if it mends them; the learning controller's z "
                "learning does not yet follow a model with an onset (docs/model_fit.md)",
            )
    f.set_defaults(actuation_onset=False)
    f.add_argument(
        "--holdout", type=float, default=0.3, help="last fraction kept for validation (default 0.3)"
    )
    f.add_argument(
        "--fit-also",
        default="",
        metavar="NAME,...",
        help="also fit these arm parameters (measured geometry stays fixed otherwise), e.g. rest_length_m",
    )
    f.add_argument(
        "--hold",
        default="",
        metavar="NAME,...",
        help="keep these parameters at the initial arm's values, e.g. a weighed elongation_gravity_load_pa",
    )
    f.add_argument(
        "--tip-sigma",
        type=float,
        default=None,
        metavar="M",
        help="the camera's noise σ in m (default 0.0005): it weighs the tip residuals and sets the "
        "verdict's 'within noise' limit (2 σ); the fit warns where the record's settled holds "
        "scatter far from it",
    )
    f.add_argument(
        "--max-evaluations",
        type=int,
        default=200,
        help="simulation budget per fit stage (default 200); a fit that needs more did not converge",
    )
    f.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="threads the fit's independent candidates run on (default: 2 where the process may use "
        "two cores and numba's threading layer is thread-safe, else 1); the figures are the same",
    )
    cli.add_outputs(f, "out/fit")
    return p


#: how often (s of the experiment's time) ``fit_arm experiment`` saves a checkpoint by default:
#: a kill loses at most this and the hold then running; a checkpoint holds the rig's step for
#: tens of ms (``docs/model_fit.md``, "An interrupted experiment")
CHECKPOINT_PERIOD_S = 15.0


def partial_dir(out: Path) -> Path:
    """Where an interrupted experiment keeps its parts: beside ``--out``."""
    return out.with_name(f"{out.name}.partial")


def _fingerprint(scenario, design, seed: int) -> dict:
    """What a resumed experiment must share with the part it continues."""
    import hashlib

    import numpy as np

    c = scenario.controller
    digest = hashlib.sha256(np.ascontiguousarray(design.commands).tobytes()).hexdigest()
    return {
        "scenario": scenario.name,
        "station": scenario.station,
        "seed": seed,
        "command_period_s": c.period_s,
        "command_offset_s": c.offset_s,
        "row_period_s": scenario.simulation.log_period_s,
        "design_sha256": digest,
    }


def cmd_experiment(args) -> int:
    import json

    from softarm_drake.config.scenario import load_scenario, validate_scenario
    from softarm_drake.modelfit import excitation
    from softarm_drake.modelfit import experiment as ex
    from softarm_drake.modelfit.records import read_csv

    every = args.checkpoint_every
    if not (math.isfinite(every) and every >= 0):
        raise InputError(f"--checkpoint-every must be a period in s >= 0 (0: never), got {every}")
    scenario_file = cli.resolve_file("scenario", args.scenario)
    scenario = load_scenario(scenario_file, cli.scenario_text(args))
    scenario = cli.apply_rig_options(scenario, args)
    design = ex.make_design(scenario, seed=args.seed)
    limits = scenario.controller.pressure_limit_pa
    fingerprint = _fingerprint(scenario, design, args.seed)
    partial = partial_dir(args.out)
    sweep_stale(partial)  # a run killed mid-checkpoint: its checkpoint before stands again
    kept, progress = None, {"fingerprint": fingerprint, "resume_from_s": 0.0, "parts": [], "sections": []}
    if args.resume:
        if not (partial / "progress.json").is_file():
            raise InputError(f"--resume: no interrupted experiment to resume in {partial}")
        progress = json.loads((partial / "progress.json").read_text())
        if progress.get("fingerprint") != fingerprint:
            raise InputError(
                f"--resume: {partial} holds an experiment with other settings (scenario, seed, limits or "
                "periods); rerun with the same ones, or delete it and start afresh without --resume"
            )
        if args.lcm_log is not None and args.lcm_log.exists():
            raise InputError(
                f"--lcm-log {args.lcm_log} exists (a part before may have written it): give this part "
                "a file of its own, or leave --lcm-log out to keep each part's run log with the experiment"
            )
        kept = read_csv(partial / "excitation.csv", limits, min_duration_s=0.0)  # a part may be short
        part_design = excitation.resumed(design, progress["resume_from_s"], limits)
        _adopt_killed_part_log(args, partial, progress)
    else:
        if partial.exists():
            raise InputError(
                f"{partial} holds an interrupted experiment: finish it with --resume, "
                "or delete it to start afresh"
            )
        part_design = design
    scenario = ex.experiment_scenario(scenario, part_design)
    try:
        validate_scenario(scenario)
    except ValueError as exc:
        raise InputError(str(exc)) from exc
    if scenario.station == "sim":
        from softarm_drake.sensors.rendering import require_rendering

        require_rendering(scenario.camera)
    from softarm_drake import runs
    from softarm_drake.simulation.diagram import build_diagram

    task = ex.ExperimentTask(scenario, scenario_file)
    c = scenario.controller
    controller = ex.ScheduleController(
        commands=part_design.commands, period_s=c.period_s, offset_s=c.offset_s
    )
    ad = build_diagram(scenario, controller=controller)
    run_log = None
    if ad.station.kind == "rig":
        from softarm_drake.rig.runlog import scenario_header

        header = scenario_header(scenario, "fit_arm experiment", scenario_file=str(scenario_file))
        run_log = cli.open_lcm_log(args, ad.station.bus, header)
    start = float(progress["resume_from_s"])  # the part's start in the design (s)
    offset = 0.0 if kept is None else float(kept.t[-1] + kept.dt)  # and in the joined record
    settle = 0.0 if kept is None else excitation.SETTLE_SECTION_S  # the part's own settle, in its time

    def design_time(t_part: float) -> float:
        return start + t_part - settle

    t0 = time.perf_counter()

    def part_entry(ended: str) -> dict:  # this part in progress.json and experiment.json
        return {
            "design_from_s": start,
            "record_from_s": offset,
            "ended": ended,
            "wall_time_s": time.perf_counter() - t0,
        }

    writer = BackgroundWriter("the experiment's checkpoint")

    def checkpoint(trial, root):  # what a run killed from here on would leave (written all or nothing)
        rec = ex.record_so_far(ad, root, trial, part_design, scenario)  # the logs as they are; built later
        part = part_entry(
            f"unfinished: last checkpoint {root.get_time():.0f} s in (then killed, crashed or powered off)"
        )
        snapshot = copy.deepcopy(progress)
        writer.submit(lambda: _save_part(partial, snapshot, part, kept, rec(), part_design, design_time))

    try:
        with cli.stop_requests() as stop:
            run = runs.run_task(
                scenario,
                task,
                ad,
                quiet=args.quiet,
                stop=stop,
                checkpoint=checkpoint if every > 0 else None,
                checkpoint_period_s=every or CHECKPOINT_PERIOD_S,
            )
    except BaseException:  # the error is reported as usual; what the checkpoints kept is said first
        writer.close()
        if (partial / "progress.json").is_file():
            kept_s = json.loads((partial / "progress.json").read_text()).get("kept_s", 0.0)
            print(
                f"the run failed; {partial} keeps {kept_s:.0f} s of the excitation (its last checkpoint): "
                "finish it with the same command and --resume",
                file=sys.stderr,
            )
        raise
    writer.close()  # before anything else touches the partial
    result = run.trials[0]
    rec = ex.record_from_run(result, part_design, scenario)
    complete = result.duration_s >= part_design.duration_s - 0.5 * part_design.dt
    part = part_entry("complete" if complete else stop.reason or result.link_fault or result.terminated)
    if not complete:
        return _keep_part(partial, progress, part, kept, rec, part_design, design_time, run_log, stop)
    joined = rec if kept is None else ex.join(kept, rec)
    part |= {"design_to_s": design.duration_s, "rows": len(rec.t)}
    sections = progress["sections"] + [[n, a + offset, b + offset] for n, a, b in part_design.sections]
    progress["parts"].append(part)
    _write_experiment(args, scenario, scenario_file, joined, design, sections, progress, result, run_log, t0)
    shutil.rmtree(partial, ignore_errors=True)  # the parts before, or this part's checkpoints
    return EXIT_OK


def _adopt_killed_part_log(args, partial: Path, progress: dict) -> None:
    """A part that ended without a word (its last checkpoint stands in
    ``partial``) left its run log where it was being written (beside
    ``--out``, :func:`~softarm_drake.cli.open_lcm_log`): it is that part's
    ``run_partK.lcmlog`` now, before this part's log takes the place. The
    log may end in a torn event (the file was cut mid-write)."""
    parts = progress["parts"]
    running = cli.running_lcm_log(args.out)
    if not parts or not parts[-1]["ended"].startswith("unfinished") or args.lcm_log or not running.is_file():
        return
    target = partial / f"run_part{len(parts)}.lcmlog"
    if not target.exists():
        running.replace(target)


def _save_part(partial, progress, part, kept, rec, part_design, design_time, run_log=None) -> float | None:
    """What the part ``rec`` recorded up to the step or hold it resumes
    from, joined to the parts before (``kept``), into ``partial`` with
    ``progress`` (which gains ``part``), all or nothing; the parts' run logs
    before are kept, and ``run_log`` (closed here) becomes this part's.
    Returns where in the design it resumes, or None (nothing past the
    part's settle: ``partial`` is left as it was)."""
    from softarm_drake.modelfit import experiment as ex
    from softarm_drake.modelfit.records import write_csv

    point = ex.resume_from(part_design, rec)
    if point is None:
        return None
    new = ex.cut(rec, point)
    joined = new if kept is None else ex.join(kept, new)
    resume_s = design_time(point)
    part |= {"design_to_s": resume_s, "rows": len(new.t)}
    progress["sections"] += [
        [n, a + part["record_from_s"], min(b, point) + part["record_from_s"]]
        for n, a, b in part_design.sections
        if a < point
    ]
    progress["parts"].append(part)
    progress["resume_from_s"] = resume_s
    progress["kept_s"] = float(joined.t[-1] + joined.dt)
    k = len(progress["parts"])
    with atomic_output_dir(partial) as out:
        if partial.exists():
            for old in partial.glob("run_part*.lcmlog"):  # the parts before: kept as they are
                os.link(old, out / old.name)
        write_csv(out / "excitation.csv", joined)
        if run_log is not None:
            run_log.close()
            if run_log.into_out:
                run_log.path.replace(out / f"run_part{k}.lcmlog")
        write_json(out / "progress.json", progress)
    return resume_s


def _keep_part(partial, progress, part, kept, rec, part_design, design_time, run_log, stop) -> int:
    """An interrupted part: :func:`_save_part`; the exit code of what
    stopped it (``stop``: the run's :class:`~softarm_drake.cli.StopRequests`)."""
    stopped = bool(stop.reason)
    code = stop.exit_code if stopped else EXIT_FAULT
    resume_s = _save_part(partial, progress, part, kept, rec, part_design, design_time, run_log)
    if resume_s is None:  # nothing past the part's settle: the last saved part stands
        if run_log is not None:
            run_log.close()
        where = f"; {partial} is as it was: resume with --resume" if kept is not None else "; nothing kept"
        print(
            f"{'FAULT' if not stopped else 'stopped'}: {part['ended']} within the settle{where}",
            file=sys.stderr,
        )
        return code
    print(
        f"{'stopped' if stopped else 'FAULT'}: {part['ended']}; kept {progress['kept_s']:.0f} s of the "
        f"excitation in {partial} (to {resume_s:.1f} s of its design); finish it with the same command and "
        "--resume",
        file=sys.stderr,
    )
    return code


def _write_experiment(
    args, scenario, scenario_file, rec, design, sections, progress, result, run_log, t0
) -> None:
    from softarm_drake.modelfit.plots import plot_record
    from softarm_drake.modelfit.records import write_csv

    partial = partial_dir(args.out)
    c = scenario.controller
    with atomic_output_dir(args.out) as out:
        write_csv(out / "excitation.csv", rec)
        plot_record(rec, out / "excitation.png", [tuple(x) for x in sections])
        seen = int((rec.tip[:, 0] == rec.tip[:, 0]).sum())
        summary = {
            "scenario": scenario.name,
            "scenario_file": str(scenario_file),
            "station": scenario.station,
            "data_file": "excitation.csv",
            "rows": len(rec.t),
            "row_period_s": rec.dt,
            "duration_s": float(rec.t[-1] + rec.dt),
            "design_duration_s": design.duration_s,
            "tip_frames": seen,
            "chamber_pressures": rec.chamber is not None,
            "command_period_s": c.period_s,
            "sections": [{"name": n, "start_s": a, "end_s": b} for n, a, b in sections],
            "parts": progress["parts"],
            "seed": progress["fingerprint"]["seed"],
            "checkpoint_every_s": args.checkpoint_every,  # the last part's (0: none)
            "ground_truth": result.truth_source,
            "plots": ["excitation.png"],
            "wall_time_s": time.perf_counter() - t0,
        }
        for k, _ in enumerate(progress["parts"][:-1], start=1):  # the interrupted parts' run logs
            log = partial / f"run_part{k}.lcmlog"
            if log.is_file():
                os.link(log, out / log.name)
                progress["parts"][k - 1]["lcm_log"] = log.name
        summary["lcm_log"] = cli.place_lcm_log(run_log, out)
        write_json(out / "experiment.json", summary)
    resumed = f" in {len(progress['parts'])} parts" if len(progress["parts"]) > 1 else ""
    print(
        f"wrote {args.out}/excitation.csv: {len(rec.t)} rows at {rec.dt:g} s, {seen} tip frames, "
        f"{rec.t[-1] + rec.dt:.0f} s of excitation{resumed}; plot excitation.png"
    )


def cmd_fit(args) -> int:
    import numpy as np

    from softarm_drake.config.scenario import load_scenario
    from softarm_drake.modelfit import fit as mf
    from softarm_drake.modelfit.records import read_csv

    if not 0.05 <= args.holdout <= 0.5:
        raise InputError(f"--holdout must be in [0.05, 0.5], got {args.holdout}")
    if args.max_evaluations < 1:
        raise InputError(f"--max-evaluations must be >= 1, got {args.max_evaluations}")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    tip_sigma = tip_sigma_of(args)
    if not (np.isfinite(tip_sigma) and 0 < tip_sigma < 0.05):
        raise InputError(f"--tip-sigma must be a noise level in m in (0, 0.05), got {args.tip_sigma}")
    also = tuple(n.strip() for n in args.fit_also.split(",") if n.strip())
    hold = tuple(n.strip() for n in args.hold.split(",") if n.strip())
    mf.check_names(also, hold)
    mf.check_onset(args.actuation_onset, hold)
    scenario_file = cli.resolve_file("scenario", args.scenario)
    scenario = load_scenario(scenario_file, cli.scenario_text(args))
    initial_file = cli.resolve_file("scenario", args.initial) if args.initial else scenario_file
    initial = load_scenario(initial_file).arm
    rec = read_csv(args.data, scenario.controller.pressure_limit_pa)
    if not args.quiet:
        print(f"fitting {len(rec.t)} rows ({rec.t[-1] - rec.t[0]:.0f} s) ...", file=sys.stderr)
    max_step = scenario.simulation.time_step_s or 0.025
    try:
        result = mf.fit(
            rec,
            scenario.valves,
            initial,
            max_step_s=max_step,
            hysteresis=args.hysteresis,
            mode_scaling=args.mode_scaling,
            nonlinear_elasticity=args.nonlinear_elasticity,
            actuation_onset=args.actuation_onset,
            learnt_correction=args.correction,
            valves_from_data=args.fit_valves,
            holdout=args.holdout,
            max_nfev=args.max_evaluations,
            workers=args.workers,
            tip_sigma_m=tip_sigma,
            also=also,
            hold=hold,
            progress=None if args.quiet else (lambda text: print(f"  {text} ...", file=sys.stderr)),
        )
    except mf.NonFiniteStart as exc:  # the starting arm itself cannot be simulated at this step
        print(
            f"the fit cannot start: {exc} (at the {max_step * 1e3:.1f} ms step of {scenario_file}: "
            "try a smaller simulation.time_step_s, or --initial with an arm closer to this one); "
            "nothing written",
            file=sys.stderr,
        )
        return EXIT_NO_SOLUTION
    if not result.converged:
        print(f"the fit did not converge: {result.stages[-1]['message']}; nothing written", file=sys.stderr)
        return EXIT_NO_SOLUTION
    from softarm_drake.modelfit.plots import plot_fit_pressure, plot_fit_tip

    with atomic_output_dir(args.out) as out:
        fitted_valves = result.valves if result.valve_report.get("fitted") else None
        write_arm_file(out / "arm_fitted.yaml", result.fitted, source=str(args.data), valves=fitted_valves)
        tip, pressure = result.simulated_tip, result.simulated_pressure
        plot_fit_tip(rec, tip[0], tip[1], result.split_index, out / "fit_tip.png")
        plots = ["fit_tip.png"]
        if rec.chamber is not None:
            plot_fit_pressure(rec, pressure[0], pressure[1], result.split_index, out / "fit_pressure.png")
            plots.append("fit_pressure.png")
        summary = calibration_summary(result, args, scenario_file, initial_file, plots)
        write_json(out / "fit.json", summary)
    before = np.array(result.rmse_before_m) * 1e3
    after = np.array(result.rmse_after_m) * 1e3
    print(
        f"held-out tip RMSE x/y/z: {before[0]:.2f}/{before[1]:.2f}/{before[2]:.2f} mm (initial) -> "
        f"{after[0]:.2f}/{after[1]:.2f}/{after[2]:.2f} mm (fitted); {result.wall_time_s:.1f} s"
    )
    for c in result.structure["candidates"]:
        mm = np.array(c["holdout_rmse_m"]) * 1e3
        print(f"  structure {c['structure']:14s} held-out x/y/z {mm[0]:.2f}/{mm[1]:.2f}/{mm[2]:.2f} mm")
    vr = result.valve_report
    if vr.get("fitted"):
        for ch, v in vr["channels"].items():
            dz, bits = v["dead_zone_pa"], v["dac_bits"]
            print(
                f"  valve {ch:3s} dead zone {dz['initial'] / 1e3:.1f} -> {dz['fitted'] / 1e3:.2f} kPa "
                f"[{dz['interval'][0] / 1e3:.1f}, {dz['interval'][1] / 1e3:.1f}], "
                f"fill {v['time_constant_s']['fitted'] * 1e3:.0f} ms, "
                f"exhaust {v['exhaust_time_constant_s']['fitted'] * 1e3:.0f} ms, DAC {bits['fitted']} bit"
            )
    else:
        print(f"  valves: {vr['why']}")
    print(f"kept: {result.structure['kept']} ({result.structure['why']})")
    parts = (
        ("mode scaling", "mode_scaling"),
        ("nonlinear elasticity", "nonlinear_elasticity"),
        ("actuation onset", "actuation_onset"),
    )
    for part, key in parts:
        entry = result.structure[key]
        print(f"{part}: {'kept' if entry['kept'] else 'none'} ({entry['why']})")
    print(
        f"learnt correction: {'kept' if result.structure['correction']['kept'] else 'none'} "
        f"({result.structure['correction']['why']}); model: {result.verdict['verdict']}"
    )
    print(breakdown_line(result.holdout_breakdown))
    print(settled_holds_line(result.settled_holds))
    for text in fit_warnings(result, tip_sigma):
        print(f"warning: {text}", file=sys.stderr)
    step = result.step_check
    if not step["stable"] and "why" in step:
        print(
            f"warning: the fitted model {step['why']} at the {step['step_s'] * 1e3:.1f} ms step",
            file=sys.stderr,
        )
    elif not step["stable"]:
        print(
            f"warning: the fitted modes are too stiff for the {step['step_s'] * 1e3:.1f} ms step: "
            f"RK4 amplifies them by up to {step['max_rk4_amplification']:.2f} per step (eigenvalue "
            f"{step['stiffest_eigenvalue_per_s'][0]:.0f}{step['stiffest_eigenvalue_per_s'][1]:+.0f}j /s); "
            "run the model with a smaller simulation.time_step_s",
            file=sys.stderr,
        )
    print(f"wrote {args.out}/arm_fitted.yaml and fit.json (use it with arm_file: in a scenario)")
    return EXIT_OK


def breakdown_line(b: dict) -> str:
    """The held-out breakdown (:func:`~softarm_drake.modelfit.fit.holdout_breakdown`) in one line."""

    def part(p):
        mm = "/".join(f"{x * 1e3:.1f}" for x in p["rmse_m"]) if p["rows"] else "-"
        return f"{mm} mm ({100 * p['share_of_mean_square']:.0f} %)"

    bands = []
    for band in b["by_model_tip_speed"]:
        lo, hi = band["speed_m_s"]
        name = f"tip {lo:g}-{hi:g} m/s" if hi is not None else f"tip over {lo:g} m/s"
        bands.append(f"{name} {part(band)}")
    return (
        f"held-out x/y/z where (share of the mean square): ends of holds {part(b['hold_ends'])}; "
        + "; ".join(bands)
    )


def command_text(command_pa) -> str:
    """A command as its non-zero channels in kPa (``pea 25.0, b2 23.8 kPa``; ``vented``)."""
    from softarm_drake.arm.params import CHANNELS

    parts = [f"{n} {v / 1e3:.1f}" for n, v in zip(CHANNELS, command_pa, strict=True) if v > 0]
    return ", ".join(parts) + " kPa" if parts else "vented"


def settled_holds_line(h: dict) -> str:
    """The settled holds' errors (:func:`~softarm_drake.modelfit.fit.settled_hold_errors`) in one line."""
    if not h["holds"]:
        return "settled holds of the estimation part: none to judge the rest poses by"
    mm = "/".join(f"{x * 1e3:.1f}" for x in h["rmse_m"])
    return (
        f"settled holds of the estimation part: x/y/z {mm} mm RMS over {h['holds']}, "
        f"median {h['median_error_m'] * 1e3:.1f} mm; worst {holds_text(h['worst'])}"
    )


def holds_text(holds) -> str:
    """Settled holds (``settled_hold_errors``'s ``worst`` entries) in words:
    ``12.4 mm at 53.8 s (pea 5.0 kPa), ...``."""
    return ", ".join(
        f"{w['error_norm_m'] * 1e3:.1f} mm at {w['t_s']:.1f} s ({command_text(w['command_pa'])})"
        for w in holds
    )


def write_arm_file(path: Path, params, *, source: str, valves=None) -> None:
    """The fitted arm as an arm file (``arm:``, and ``valves:`` when they were fitted)."""
    import yaml

    sections = {"arm": dc.asdict(params)}
    if valves is not None:
        sections["valves"] = dc.asdict(valves)
    body = yaml.safe_dump(sections, sort_keys=False)
    path.write_text(
        f"# The arm fitted by python -m softarm_drake.fit_arm fit to {source}.\n"
        "# Use it from a scenario with  arm_file: <this file>  (docs/model_fit.md)"
        + (": it brings the fitted valves too.\n" if valves is not None else ".\n")
        + body
    )


def fit_warnings(result, tip_sigma_m: float) -> list[str]:
    """Every warning of a fit, as the command prints them and ``fit.json``
    lists them: the parameters the record does not determine, those a
    search range stopped (:func:`bound_warnings`), a camera whose
    measured noise is not the σ assumed (:func:`camera_noise_warnings`), and
    settled holds the model misses far beyond the others
    (:func:`settled_hold_warnings`)."""
    return (
        [f"{n} is not determined by the data ({w})" for n, w in result.undetermined.items()]
        + bound_warnings(result)
        + camera_noise_warnings(result.noise.get("tip_measured_m"), tip_sigma_m)
        + settled_hold_warnings(result.settled_holds, tip_sigma_m)
    )


def settled_hold_warnings(holds: dict | None, tip_sigma_m: float) -> list[str]:
    """One line naming the worst settled holds (``FitResult.settled_holds``) that the
    model misses far beyond the others (:func:`~softarm_drake.modelfit.fit.far_holds`):
    one region of the static map fails while the rest holds, which the held-out
    figures may never show. On a rod 26 mm longer than the scenario's arm these are its
    fold's holds, and giving the arm's rest length, or freeing it, halves the error of a
    PID trial through the fold; so do the PEA's actuation onset and the fold's
    softness, which the line names where every hold it names is the extension's alone
    (the bellows vented) (docs/model_fit.md, "Two more rods")."""
    from softarm_drake.modelfit.fit import at_the_fold, far_holds

    far = far_holds(holds, tip_sigma_m)
    if not far:
        return []
    median = holds["median_error_m"]
    fold = ""
    if at_the_fold(far):  # pea alone: every bellows (b1..b4) vented
        fold = (
            "; all of them are the extension's holds with the bellows vented, where the PEA starts to "
            "extend: try the PEA's actuation onset (--actuation-onset-auto, or --actuation-onset), or free "
            "the fold's softness (--fit-also elongation_preload_softness_m)"
        )
    return [
        f"the model misses settled holds by {holds_text(far)}, against a median hold's "
        f"{median * 1e3:.1f} mm: its static map does not follow the arm there (where the arm's geometry "
        "differs from the scenario's, give it in the --initial scenario's arm, or free it with --fit-also, "
        f"e.g. rest_length_m{fold})"
    ]


def bound_warnings(result) -> list[str]:
    """One line per parameter the fit's search range stopped (``FitResult.at_bound``;
    a physical limit, such as a rigid chamber's coupling of 0, is an answer, not a warning)."""
    return [
        f"{n} ended at the {e['side']} end of its search range ({e['bound']:.4g}): the record would "
        "take it further, so the range is too narrow for this arm (start from an arm closer to it, "
        "--initial) or it stands in for something the model lacks"
        for n, e in result.at_bound.items()
        if e["kind"] == "search range"
    ]


#: the record's measured camera noise may differ from the assumed σ by this factor either way unwarned
NOISE_MISMATCH = 1.5


def tip_sigma_of(args) -> float:
    """The camera σ (m) a fit command assumes: ``--tip-sigma`` or the default."""
    from softarm_drake.modelfit.fit import TIP_SIGMA_M

    return TIP_SIGMA_M if args.tip_sigma is None else float(args.tip_sigma)


def camera_noise_warnings(measured_m, assumed_m: float) -> list[str]:
    """A line where the tip noise measured from the record's settled holds
    (``noise.tip_measured_m``, model-free) is more than :data:`NOISE_MISMATCH`
    times the camera σ the fit assumed, or less than its inverse: the
    weights and the verdict's limit (2 σ) then do not describe this camera.
    Nothing where the record has too few settled frames to measure it."""
    from softarm_drake.modelfit.fit import ADEQUATE_NOISE

    if measured_m is None:
        return []
    ratio = measured_m / assumed_m
    if 1.0 / NOISE_MISMATCH <= ratio <= NOISE_MISMATCH:
        return []
    return [
        f"the record's tip noise, measured at its settled holds, is {measured_m * 1e3:.2f} mm, "
        f"{ratio:.1f} times the camera's {assumed_m * 1e3:.2f} mm the fit assumed (its weights and the "
        f"verdict's within-noise limit of {ADEQUATE_NOISE * assumed_m * 1e3:.2f} mm): "
        "give the camera's σ with --tip-sigma"
    ]


def calibration_summary(result, args, scenario_file, initial_file, plots) -> dict:
    params = {}
    for name in result.names:
        params[name] = {
            "initial": getattr(result.initial, name),
            "fitted": getattr(result.fitted, name),
            "standard_error": result.standard_error[name],
            "determined": name not in result.undetermined,
            "warning": result.undetermined.get(name),
            # None, or where it ended: {"side", "bound", "kind": "search range" | "physical limit"}
            "at_bound": result.at_bound.get(name),
        }
    tip_sigma = tip_sigma_of(args)
    return {
        "data_file": str(args.data),
        "scenario_file": str(scenario_file),
        "initial_from": str(initial_file),
        "parameters": params,
        "warnings": fit_warnings(result, tip_sigma),
        "tip_sigma_m": tip_sigma,
        "holdout_fraction": args.holdout,
        "holdout_start_s": result.split_time_s,
        "tip_rmse_holdout_m": {
            "before": result.rmse_before_m,
            "after": result.rmse_after_m,
            "axes": ["x", "y", "z"],
        },
        "noise": result.noise,
        "structure": result.structure,
        "valves": result.valve_report,
        "verdict": result.verdict,
        "holdout_breakdown": result.holdout_breakdown,
        "settled_holds": result.settled_holds,
        "step_check": result.step_check,
        "stages": result.stages,
        "converged": result.converged,
        "wall_time_s": result.wall_time_s,
        "workers": result.workers,
        "arm_file": "arm_fitted.yaml",
        "plots": plots,
    }


@cli.command(build_parser)
def main(args) -> int:
    return {"experiment": cmd_experiment, "fit": cmd_fit}[args.command](args)


if __name__ == "__main__":
    cli.run(main)
