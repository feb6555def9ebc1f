"""One skeleton for every command (``python -m softarm_drake.<command>``).

Each command module builds its parser here, so every command spells its
options the same way, and runs through :func:`command`, so every command
fails the same way:

* parser conventions: :func:`parser` (description, ``examples:`` epilog),
  :func:`add_scenario` (``--scenario FILE|NAME``: a file or a built-in
  scenario, resolved by :func:`softarm_drake.resources.resolve`),
  :func:`add_outputs` (``--out``, ``--quiet``), :func:`add_lcm_url`,
  :func:`add_meshcat` (a live Meshcat on localhost unless told otherwise);
* the error and exit-code path: :func:`command` parses ``argv`` and maps :class:`InputError` to
  a one-line ``error: ...`` and exit 2, :class:`NoSolutionError` to exit 1,
  Ctrl-C (SIGINT, always a ``KeyboardInterrupt``, even in a process
  started with SIGINT ignored) to exit 130, and SIGTERM or SIGHUP (raised as
  :class:`Terminated`, so every ``finally`` runs) to exit 128 + the signal
  number (143, 129); a command returns 0 or 3 (a fault during the run);
* output: :func:`progress` (tqdm on stderr, off with ``--quiet``); every
  printed or written table goes through :mod:`softarm_drake.io.tables`.

Commands write their outputs all-or-nothing (:mod:`softarm_drake.io.outputs`).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import signal
import sys
import threading
from pathlib import Path

from softarm_drake import resources
from softarm_drake.errors import EXIT_INPUT, EXIT_NO_SOLUTION, InputError, NoSolutionError

EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 128 + signal.SIGTERM


class Terminated(BaseException):
    """SIGTERM or SIGHUP (a closed terminal), raised in the main thread so
    every ``finally`` runs (a process that drives valves vents on its way
    out). ``str(exc)`` is the signal's name, ``exc.signum`` its number."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _raise_terminated(signum, frame):
    raise Terminated(signum)


#: what each handled signal does while a command runs (the previous handlers come back after)
_HANDLERS = {
    signal.SIGINT: signal.default_int_handler,
    signal.SIGTERM: _raise_terminated,
    signal.SIGHUP: _raise_terminated,
}


def stop_reason(exc: BaseException) -> str:
    """Why a command stopped, for its summary and last status: Ctrl-C, a
    signal, or the error."""
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted (SIGINT)"
    if isinstance(exc, Terminated):
        return f"terminated ({exc})"
    return f"an error: {exc!r}"


@contextlib.contextmanager
def signals_held():
    """Hold SIGINT, SIGTERM and SIGHUP while the block runs (they are
    delivered when it ends): a second Ctrl-C cannot cut a shutdown path, the
    VENT and the summary after it, short. Main thread only; elsewhere a no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, set(_HANDLERS))
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


class StopRequests:
    """The signals that asked a run to stop (:func:`stop_requests`)."""

    def __init__(self):
        self.reason, self.signum = "", 0

    def __call__(self, root_context=None) -> str:
        """The first signal's stop reason (:func:`stop_reason`), or ""."""
        return self.reason

    @property
    def exit_code(self) -> int:
        """The exit code :func:`command` gives the same signal raised (128 + its number)."""
        return 128 + self.signum


@contextlib.contextmanager
def stop_requests():
    """While the block runs, the first SIGINT, SIGTERM or SIGHUP asks the
    run to stop instead of raising: the returned :class:`StopRequests` says
    why, and a trial runner that polls it (``run_trials(stop=...)``) ends the
    trial at its next step, keeps what it recorded, and vents (a job that can
    be resumed saves its part). A second signal raises as usual
    (:data:`_HANDLERS`), so a stuck run still stops. Main thread only;
    elsewhere nothing is caught."""
    requests = StopRequests()
    if threading.current_thread() is not threading.main_thread():
        yield requests
        return

    def ask(signum, frame):
        if requests.reason:  # the second one: out, as without this block
            _HANDLERS[signum](signum, frame)
        requests.reason = stop_reason(KeyboardInterrupt() if signum == signal.SIGINT else Terminated(signum))
        requests.signum = signum

    previous = {sig: signal.signal(sig, ask) for sig in _HANDLERS}
    try:
        yield requests
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def command(build_parser, *, default_subcommand: str | None = None):
    """Decorate a command's ``main(args) -> int``: the wrapper takes ``argv``
    (default ``sys.argv[1:]``), parses it with ``build_parser()`` (argparse
    itself exits 2 on malformed options) and runs the shared error path.

    ``default_subcommand``: a first argument that is not one of the parser's
    sub-commands means this one (``plan --scene X`` = ``plan path --scene X``)."""

    def decorate(func):
        @functools.wraps(func)
        def wrapper(argv=None):
            argv = sys.argv[1:] if argv is None else [str(a) for a in argv]
            parser = build_parser()
            if default_subcommand is not None and argv and argv[0] not in _subcommands(parser):
                if argv[0] not in ("-h", "--help"):
                    argv = [default_subcommand, *argv]
            restore = {}
            if threading.current_thread() is threading.main_thread():
                restore = {sig: signal.signal(sig, handler) for sig, handler in _HANDLERS.items()}
            try:
                return func(parser.parse_args(argv))
            except InputError as exc:
                print(f"error: {exc}", file=sys.stderr)
                return EXIT_INPUT
            except NoSolutionError as exc:
                print(f"no solution: {exc}", file=sys.stderr)
                return EXIT_NO_SOLUTION
            except KeyboardInterrupt:
                print("interrupted", file=sys.stderr)
                return EXIT_INTERRUPTED
            except Terminated as exc:
                print(f"terminated ({exc})", file=sys.stderr)
                return 128 + exc.signum
            finally:
                for sig, handler in restore.items():
                    signal.signal(sig, handler)

        return wrapper

    return decorate


def _subcommands(parser) -> set[str]:
    return {name for a in parser._actions if isinstance(a, argparse._SubParsersAction) for name in a.choices}


def run(main) -> None:
    """``if __name__ == "__main__": cli.run(main)``."""
    sys.exit(main())


def parser(prog: str, description: str, examples: str = "", **kw) -> argparse.ArgumentParser:
    """A command's parser: ``python -m softarm_drake.<prog>``, with examples."""
    return argparse.ArgumentParser(
        prog=f"python -m softarm_drake.{prog}",
        description=description,
        epilog=f"examples:\n{examples.rstrip()}\n" if examples else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        **kw,
    )


def add_scenario(
    p, default: str | None, *, kind: str = "scenario", flag: str = "", required: bool = False, help: str = ""
):
    """``--scenario FILE|NAME`` (``--scene`` for ``kind="scene"``): a file, or
    the name of a built-in one; resolve it with :func:`resolve_file`."""
    where = {"scenario": "diagrams/", "scene": "planning/"}[kind]
    text = help or f"{kind} YAML file, or the name of a built-in {kind} ({where}*.yaml)"
    if default is not None:
        text += f" (default: {default})"
    p.add_argument(flag or f"--{kind}", default=default, metavar="FILE|NAME", help=text, required=required)
    if kind == "scenario" and not flag:
        p.add_argument(
            "--scenario-text",
            default="",
            metavar="YAML",
            help="YAML layered over the scenario before it is checked, as Drake's hardware_sim does "
            '(e.g. "{task: {trials: 3}, valves: {dead_zone_pa: 3000}}")',
        )


def scenario_text(args) -> str:
    """The ``--scenario-text`` a command was given ('' if none or no such option)."""
    return getattr(args, "scenario_text", "") or ""


def resolve_file(kind: str, value, *, relative_to=()) -> Path:
    """The file a ``--scenario`` / ``--scene`` value names (InputError if none)."""
    return resources.resolve(kind, value, relative_to=relative_to)


def add_outputs(p, default_out: str | None):
    """``--out DIR`` (unless ``default_out`` is None: the command names its
    own output) and ``--quiet``."""
    if default_out is not None:
        p.add_argument(
            "--out", type=Path, default=Path(default_out), help=f"output directory (default: {default_out}/)"
        )
    p.add_argument("--quiet", action="store_true", help="no progress bar or chatter")


def add_lcm_url(p, what: str = "the scenario's rig.lcm.lcm_url"):
    p.add_argument("--lcm-url", metavar="URL", help=f"DrakeLcm URL (overrides {what})")


def add_meshcat(p, *, record: bool = False):
    p.add_argument("--meshcat", action="store_true", help="serve a live Meshcat view (localhost)")
    p.add_argument(
        "--meshcat-host",
        default="localhost",
        help="interface Meshcat listens on (default localhost; '*' = every interface, exposed)",
    )
    p.add_argument(
        "--meshcat-port", type=int, default=None, help="Meshcat port (default: first free from 7000)"
    )
    if record:
        p.add_argument(
            "--record", type=Path, metavar="FILE.html", help="write a self-contained Meshcat recording"
        )


def add_lcm_log(p):
    """``--lcm-log FILE`` / ``--no-lcm-log``: where the run's LCM log goes
    (default: ``run.lcmlog`` in ``--out``)."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--lcm-log",
        type=Path,
        metavar="FILE",
        help="write the run's LCM log here (default: run.lcmlog in --out)",
    )
    g.add_argument("--no-lcm-log", action="store_true", help="do not record the run's LCM traffic")


#: the rig options of add_lcm_url / add_lcm_log, by argparse name
RIG_OPTIONS = {"lcm_url": "--lcm-url", "lcm_log": "--lcm-log", "no_lcm_log": "--no-lcm-log"}


def apply_rig_options(scenario, args):
    """``scenario`` with ``--lcm-url`` applied; each rig option given for a
    scenario without ``station: rig`` is refused (InputError naming it)."""
    import dataclasses as dc

    from softarm_drake.rig.config import with_lcm_url

    for name, flag in RIG_OPTIONS.items():
        if getattr(args, name, None) not in (None, False) and scenario.station != "rig":
            raise InputError(f"{flag} applies to scenarios with station: rig")
    if getattr(args, "lcm_url", None) is not None:
        scenario = dc.replace(scenario, rig=with_lcm_url(scenario.rig, args.lcm_url))
    return scenario


def open_lcm_log(args, bus, header: dict):
    """The run log ``--lcm-log`` / ``--no-lcm-log`` ask for (None: none). By
    default it is written beside ``--out`` while the run goes on (a crashed
    run keeps it there) and moved into ``--out`` by :func:`place_lcm_log`."""
    if args.no_lcm_log:
        return None
    from softarm_drake.rig.runlog import RunLog

    path = args.lcm_log or running_lcm_log(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    log = RunLog(bus, path, header)
    log.into_out = args.lcm_log is None
    return log


def running_lcm_log(out: Path) -> Path:
    """Where the default run log is written while the run goes on (beside ``out``)."""
    return out.with_name(f".{out.name}.run.lcmlog.partial")


def place_lcm_log(log, out_dir: Path) -> dict | None:
    """Close the run log and (by default) move it into ``out_dir`` as
    ``run.lcmlog``; returns its summary entry."""
    if log is None:
        return None
    log.close()
    path = log.path
    if log.into_out:
        path = out_dir / "run.lcmlog"
        log.path.replace(path)
    return {"file": "run.lcmlog" if log.into_out else str(path), "events": log.events}


def finish_outputs(args, log, summary: dict, json_name: str, rerun=None) -> None:
    """``summary`` as ``json_name``, the run log and (``rerun``: a
    :class:`~softarm_drake.viz.rerun_view.RerunSession`) ``run.rrd`` into ``--out``, all or nothing."""
    from softarm_drake.io.outputs import atomic_output_dir, write_json

    with atomic_output_dir(args.out) as out:
        summary["lcm_log"] = place_lcm_log(log, out)
        if rerun is not None:
            summary["rerun_view"] = rerun.close(out / "run.rrd")
        write_json(out / json_name, summary)


def start_meshcat(args):
    """The live Meshcat ``--meshcat`` asks for (None without it)."""
    if not getattr(args, "meshcat", False):
        return None
    from softarm_drake.viz.meshcat_viz import make_meshcat

    meshcat = make_meshcat(args.meshcat_host, args.meshcat_port)
    print(f"Meshcat: {meshcat.web_url()}", flush=True)
    return meshcat


def keep_meshcat_open(meshcat) -> None:
    """Keep a live viewer up until Enter, when someone is at the terminal."""
    if meshcat is not None and sys.stdin.isatty():
        input(f"Meshcat is still serving {meshcat.web_url()}; press Enter to exit. ")


def progress(*, total, unit: str, desc: str, quiet: bool):
    """A tqdm progress bar on stderr (disabled with ``--quiet``)."""
    from tqdm import tqdm

    return tqdm(total=total, unit=unit, desc=desc, disable=quiet, file=sys.stderr, smoothing=0.1)


def add_lab_tools(p, *, mcap: bool = True, images: bool = False):
    """``--rerun-view [serve|save]`` (the run in Rerun, served on localhost
    and saved as ``run.rrd`` in ``--out``) and its ports; with ``mcap``
    ``--mcap FILE`` (the run as a ROS 2 bag), with ``images`` ``--mcap-images``."""
    if mcap:
        p.add_argument(
            "--mcap",
            type=Path,
            metavar="FILE",
            help="also write the run as a ROS 2 bag (MCAP, ros2 encoding): ros2 bag play, Foxglove",
        )
    if images:
        p.add_argument(
            "--mcap-images",
            action="store_true",
            help="--mcap with camera: !Rendered: also every camera frame (sensor_msgs/Image; large)",
        )
    p.add_argument(
        "--rerun-view",
        nargs="?",
        const="serve",
        choices=("serve", "save"),
        help="show the run in Rerun: serve (default) = a web viewer on localhost and --out/run.rrd; "
        "save = run.rrd only",
    )
    p.add_argument(
        "--rerun-port", type=int, help="--rerun-view: the data server's port (default: a free one)"
    )
    p.add_argument(
        "--rerun-web-port", type=int, help="--rerun-view: the web viewer's port (default: a free one)"
    )


def check_lab_tools(args) -> None:
    """The lab-tool options given are consistent (InputError naming the one that is not)."""
    bag = getattr(args, "mcap", None)
    if getattr(args, "mcap_images", False) and bag is None:
        raise InputError("--mcap-images applies with --mcap FILE")
    if bag is not None and bag.suffix != ".mcap":
        raise InputError(f"--mcap: the file must end in .mcap, got {bag}")
    if bag is not None and bag.is_dir():
        raise InputError(f"--mcap: {bag} is a directory")
    for flag, value in (("--rerun-port", args.rerun_port), ("--rerun-web-port", args.rerun_web_port)):
        if value is not None:
            if args.rerun_view is None:
                raise InputError(f"{flag} applies with --rerun-view")
            if not 1 <= value <= 65535:
                raise InputError(f"{flag} must be a port number 1-65535, got {value}")


def start_rerun(args, name: str):
    """The Rerun session ``--rerun-view`` asks for (None: none), writing beside ``--out``."""
    if args.rerun_view is None:
        return None
    from softarm_drake.viz.rerun_view import RerunSession

    return RerunSession(
        args.out.with_name(f".{args.out.name}.run.rrd.partial"),
        serve=args.rerun_view == "serve",
        grpc_port=args.rerun_port,
        web_port=args.rerun_web_port,
        name=name,
    )


def keep_rerun_open(args, rrd) -> None:
    """After the run: serve the saved recording again until Enter, when
    someone is at the terminal (the viewer keeps what it received anyway)."""
    if args.rerun_view != "serve" or rrd is None or not sys.stdin.isatty():
        return
    from softarm_drake.viz.rerun_view import serve_file

    session = serve_file(rrd, grpc_port=args.rerun_port, web_port=args.rerun_web_port)
    try:
        input(f"Rerun is still serving the run at {session.viewer_url}; press Enter to exit. ")
    finally:
        session.discard()
