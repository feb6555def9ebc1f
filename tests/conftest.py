"""Shared fixtures and helpers."""

import contextlib
import importlib
import io
import os
import subprocess
import sys
from pathlib import Path

import pytest

# One compiled-kernel thread and one BLAS thread per test worker when the
# workers already fill the cores (``make test`` runs ``-n 2`` on two): numba's
# parallel loops and OpenBLAS would otherwise start a thread per core in every
# worker (and in every command a test starts), and the oversubscribed cores ran
# the model-fit tests 18 % slower (2 min 41 s against 2 min 12 s,
# tests/test_modelfit.py, -n 2) and the knowledge, tracking and control-test
# tests 25 % slower (60-78 s against 44-57 s, OpenBLAS's threads spinning
# between calls; measured 2026-12-25). Set before numba and numpy are imported;
# a NUMBA_NUM_THREADS or OPENBLAS_NUM_THREADS of the caller's own stays.
if "PYTEST_XDIST_WORKER_COUNT" in os.environ:
    _cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    _per_worker = str(max(1, _cores // int(os.environ["PYTEST_XDIST_WORKER_COUNT"])))
    os.environ.setdefault("NUMBA_NUM_THREADS", _per_worker)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", _per_worker)

REPO = Path(__file__).resolve().parents[1]
DIAGRAMS = REPO / "diagrams"


def run_module(module: str, *args, timeout: float = 600, cwd=REPO, isolated: bool = False):
    """``python -m module args``: a CompletedProcess with its exit code,
    stdout and stderr.

    By default the command runs in this process, through its own
    ``main(argv)`` (what ``python -m`` calls: the same parsing, error path
    and exit codes), with stdout and stderr captured and the working
    directory ``cwd`` meanwhile; a new interpreter per call would cost 2-4 s
    of imports, a tenth of the suite. ``isolated=True`` starts a real
    subprocess, for what needs one: signals, a kill, another interpreter's
    imports, output that C++ writes straight to the file descriptors, a
    ``timeout``. A command given ``--lcm-url`` always gets one: it talks to
    another process under wall-clock watchdogs, which the test process's own
    state (its heap, the threads earlier commands left) must not stall."""
    argv = [str(a) for a in args]
    isolated = isolated or "--lcm-url" in argv
    if not isolated:
        main = getattr(importlib.import_module(module), "main", None)
        if callable(main):
            return _run_in_process(main, module, argv, cwd)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run(
        [sys.executable, "-m", module, *argv],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        env=env,
    )


def _run_in_process(main, module: str, argv: list[str], cwd) -> subprocess.CompletedProcess:
    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    try:
        os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as exc:  # argparse: --help (0) and malformed options (2)
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        os.chdir(here)
        import matplotlib.pyplot as plt

        plt.close("all")  # a command's figures do not pile up in the test process
    return subprocess.CompletedProcess(
        [sys.executable, "-m", module, *argv], int(code or 0), out.getvalue(), err.getvalue()
    )


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture(scope="session", autouse=True)
def _test_log_dir(tmp_path_factory):
    """Where helpers that start a background process put its log (``test_rig._emulator``):
    under pytest's own base temporary directory, which pytest prunes to its last few runs,
    so no run leaves files in the system's temporary directory."""
    global LOG_DIR
    LOG_DIR = tmp_path_factory.mktemp("process_logs")
    yield LOG_DIR


#: set for the session by :func:`_test_log_dir`
LOG_DIR: Path | None = None


@contextlib.contextmanager
def short_tmpdir_env():
    """An environment whose ``TMPDIR`` is a fresh directory removed afterwards, for a
    program that leaves files in it (Chromium's singleton socket and lock). Short on
    purpose: a Unix socket's path must fit in 108 bytes, which a pytest ``tmp_path``
    under xdist (``.../popen-gw0/test_.../``) does not leave room for, and Chromium
    then aborts."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="sa") as d:
        yield dict(os.environ, TMPDIR=d)


def _rendering_problem() -> str:
    from softarm_drake.sensors.rendering import rendering_problem

    return rendering_problem()


#: tests that render with Drake's VTK engine: skipped, with the reason, where it cannot run
needs_rendering = pytest.mark.skipif(
    bool(_rendering_problem()), reason=f"no headless rendering: {_rendering_problem()}"
)


def pytest_collection_modifyitems(config, items):
    """Long tests first, so that two workers (``make test``: ``-n 2``) do not
    end with one of them alone on a long test: the modules that hold a
    ``slow`` test run first and, within each, the slow tests first. A
    module's tests stay together (its module-scoped fixtures are set up
    once per worker). Deterministic, as pytest-xdist requires."""

    def slow(item):
        return item.get_closest_marker("slow") is not None

    modules = {}
    for i, item in enumerate(items):
        modules.setdefault(item.module.__name__ if item.module else "", []).append((i, item))
    has_slow = {name: any(slow(it) for _, it in group) for name, group in modules.items()}
    first_index = {name: group[0][0] for name, group in modules.items()}

    def key(pair):
        i, item = pair
        name = item.module.__name__ if item.module else ""
        return (not has_slow[name], first_index[name], not slow(item), i)

    items[:] = [item for _, item in sorted(enumerate(items), key=key)]
