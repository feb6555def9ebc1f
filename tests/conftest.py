"""Shared fixtures and helpers."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DIAGRAMS = REPO / "diagrams"


def run_module(module: str, *args, timeout: float = 600, cwd=REPO):
    """Run ``python -m module args`` and return the CompletedProcess."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run(
        [sys.executable, "-m", module, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        env=env,
    )


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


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
