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
