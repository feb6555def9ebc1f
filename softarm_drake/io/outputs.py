"""Writing command outputs: all-or-nothing directories and strict JSON.

Commands write into a temporary sibling of the output directory and rename
it into place when everything succeeded, so an error or Ctrl-C never leaves a
half-written result (``docs/architecture.md``).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np


def to_jsonable(value):
    """numpy -> Python; NaN/inf -> None (JSON has neither); a fixed pose
    (Drake's schema ``Transform``) -> translation and roll-pitch-yaw degrees."""
    if hasattr(value, "GetDeterministicValue"):  # pydrake.common.schema.Transform
        from pydrake.math import RollPitchYaw

        X = value.GetDeterministicValue()
        return {
            "translation": to_jsonable(X.translation()),
            "rpy_deg": to_jsonable(np.degrees(RollPitchYaw(X.rotation()).vector())),
        }
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    return value


def write_json(path: Path, data) -> None:
    path.write_text(json.dumps(to_jsonable(data), indent=2, allow_nan=False) + "\n")


@contextlib.contextmanager
def atomic_output_dir(out: str | os.PathLike):
    """Yield a temporary directory; on success it replaces ``out``."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    os.chmod(tmp, 0o755)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, out)


def atomic_write_file(path: str | os.PathLike, data: bytes | str) -> None:
    """Write a single file via a temporary file and rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.tmp-", dir=path.parent)
    mode = "wb" if isinstance(data, bytes) else "w"
    with os.fdopen(fd, mode) as f:
        f.write(data)
    os.replace(tmp, path)


class BackgroundWriter:
    """Writes, one at a time, on a thread of its own, so that a loop that
    must keep time (a run's step, the rig waiting for its next command) only
    hands over what to write. The latest wins: :meth:`submit` while a write
    runs replaces the one waiting, if any. A write that raises is reported
    once on stderr (naming ``what``) and does not stop the loop; the next
    write is tried as usual. :meth:`close` waits for the running write and
    then the waiting one (a run that fails keeps its latest checkpoint).

    Written by hand: ``concurrent.futures`` would queue every submission
    (a slow disk would fall further and further behind) where a checkpoint
    only needs the latest."""

    def __init__(self, what: str):
        self._what = what
        self._cv = threading.Condition()
        self._pending = None
        self._closed = False
        self._failed = ""
        self._thread = threading.Thread(target=self._loop, name=f"writer: {what}", daemon=True)
        self._thread.start()

    def submit(self, write) -> None:
        """Run ``write()`` when the writer is free (replacing a waiting one)."""
        with self._cv:
            if not self._closed:
                self._pending = write
                self._cv.notify()

    def _loop(self) -> None:
        while True:
            with self._cv:
                while self._pending is None and not self._closed:
                    self._cv.wait()
                if self._pending is None:  # closed, nothing waiting
                    return
                write, self._pending = self._pending, None
            try:
                write()
            except Exception as exc:  # noqa: BLE001 (reported; the loop goes on)
                if not self._failed:
                    self._failed = f"{type(exc).__name__}: {exc}"
                    print(f"warning: {self._what} failed ({self._failed}); the run goes on", file=sys.stderr)

    def close(self) -> str:
        """Wait for the running write, then the waiting one; later
        submissions are ignored. Returns the first failure ('' = none)."""
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        self._thread.join()
        return self._failed
