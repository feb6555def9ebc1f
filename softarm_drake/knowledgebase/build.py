"""Building the knowledge database [XU22 §3.2] (``docs/knowledge.md``).

Every reachable point of the grid is a task: 30 repeated trials from home
with the scenario's controller (norm-optimal ILC by default), simulated by
the vectorised batch simulator (:mod:`softarm_drake.simulation.batch`: the
same dynamics and control law as the Drake systems). The first ``steps``
control outputs (5 channels) of the last trial are stored, rounded to Pa.

Reachable points, in grid order, are cut into chunks of ``chunk_size``; a
chunk is a pure function of the build spec and its index (its camera-noise
seed is derived from both), so chunks can run in any order, in a process
pool or on Dask, and a resumed build reproduces an uninterrupted one byte
for byte. Each finished chunk is written atomically to ``FILE.parts/``; the
final file is assembled at the end and the parts removed.
"""

import contextlib
import dataclasses as dc
import hashlib
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from softarm_drake.errors import InputError

#: the paper's positive-pressure workspace box [XU22 §2.2, §3.2]
PAPER_BOX = ((-0.202, -0.202, 0.574), (0.202, 0.202, 0.990))


@dc.dataclass
class BuildSpec:
    """Everything that determines a database's content: the scenario's plant,
    valves, camera and controller (plain dataclasses, so a spec pickles to
    worker processes) and the build settings."""

    arm: object  # ArmParams
    valves: object  # ValveParams
    camera: object  # CameraParams
    controller: object  # PidIlcParams
    log_period_s: float = 0.05
    spacing_m: float = 0.01
    bounds_min: tuple = PAPER_BOX[0]
    bounds_max: tuple = PAPER_BOX[1]
    home_m: tuple = (0.0, 0.0, 0.604)
    trials: int = 30
    trial_duration_s: float = 10.0
    steps: int = 50
    time_step_s: float = 0.05
    chunk_size: int = 2048
    seed: int = 0

    @classmethod
    def from_scenario(cls, scenario, **settings) -> "BuildSpec":
        """The spec of a database built for ``scenario`` (a Scenario)."""
        return cls(
            arm=scenario.arm,
            valves=scenario.valves,
            camera=scenario.camera,
            controller=scenario.controller,
            log_period_s=scenario.simulation.log_period_s,
            **settings,
        )

    def grid(self):
        """(origin index (3,), shape (3,)): grid nodes at multiples of the
        spacing inside the bounds."""
        s = self.spacing_m
        lo = np.ceil(np.asarray(self.bounds_min) / s - 1e-9).astype(np.int64)
        hi = np.floor(np.asarray(self.bounds_max) / s + 1e-9).astype(np.int64)
        return lo, hi - lo + 1

    def points(self) -> np.ndarray:
        lo, shape = self.grid()
        idx = np.indices(tuple(shape)).reshape(3, -1).T
        return (idx + lo) * self.spacing_m

    def params(self) -> dict:
        return {
            "arm": dc.asdict(self.arm),
            "valves": dc.asdict(self.valves),
            "camera": dc.asdict(self.camera),
            "controller": dc.asdict(self.controller),
        }

    def settings(self) -> dict:
        return {
            "spacing_m": self.spacing_m,
            "bounds_min": list(self.bounds_min),
            "bounds_max": list(self.bounds_max),
            "home_m": list(self.home_m),
            "trials": self.trials,
            "trial_duration_s": self.trial_duration_s,
            "steps": self.steps,
            "time_step_s": self.time_step_s,
            "chunk_size": self.chunk_size,
            "seed": self.seed,
        }

    def params_hash(self) -> str:
        blob = json.dumps(self.params(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def spec_hash(self) -> str:
        blob = json.dumps({"params": self.params(), "settings": self.settings()}, sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


def validate_spec(spec: BuildSpec) -> None:
    if not (np.isfinite(spec.spacing_m) and spec.spacing_m >= 0.002):
        raise InputError(f"--spacing must be at least 0.002 m, got {spec.spacing_m}")
    if spec.trials < 1:
        raise InputError(f"--trials must be >= 1, got {spec.trials}")
    if spec.chunk_size < 1:
        raise InputError("--chunk-size must be >= 1")
    lo, hi = np.asarray(spec.bounds_min, float), np.asarray(spec.bounds_max, float)
    if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite(np.r_[lo, hi])) or np.any(lo > hi):
        raise InputError("--bounds must be 6 finite numbers: xmin ymin zmin xmax ymax zmax, min <= max")
    if np.any(spec.grid()[1] < 1):
        raise InputError("the bounds contain no grid point at this spacing")
    if spec.steps > int((spec.trial_duration_s - spec.controller.offset_s) / spec.controller.period_s) + 1:
        raise InputError("the trial is too short for the stored steps")


def reachable_mask(spec: BuildSpec) -> np.ndarray:
    from softarm_drake.arm import statics
    from softarm_drake.arm.params import derive_model

    model = derive_model(spec.arm)
    return statics.reachability(model, spec.points()).reachable


def chunk_ranges(n: int, size: int) -> list[tuple[int, int]]:
    return [(i, min(i + size, n)) for i in range(0, n, size)]


def build_chunk(spec: BuildSpec, chunk: int, targets: np.ndarray) -> np.ndarray:
    """(n, steps, 5) uint16: the last trial's first ``steps`` channel outputs."""
    from softarm_drake.arm.params import derive_model
    from softarm_drake.controllers import output_stage as stage
    from softarm_drake.controllers import quadrant
    from softarm_drake.simulation.batch import StationModel, learning_design, run_batch
    from softarm_drake.timeline import make_timeline
    from softarm_drake.valves.proportional import pressure_resolution

    c = spec.controller
    if c.output_resolution_pa < 0:
        c = dc.replace(c, output_resolution_pa=pressure_resolution(spec.valves))
    tl = make_timeline(spec.time_step_s, spec.camera, c.period_s, c.offset_s, spec.log_period_s)
    seed = (spec.seed * 1_000_003 + chunk) % 2**32
    sm = StationModel(derive_model(spec.arm), spec.valves, spec.camera, c, tl, seed=seed)

    n_steps = stage.steps_per_trial(c, spec.trial_duration_s)
    design = None
    if c.ilc.law == "norm_optimal":
        design = learning_design(sm, spec.home_m, targets, n_steps, exact_norm=False)
    res = run_batch(
        sm, spec.home_m, targets, spec.trials, spec.trial_duration_s, design=design, metrics=False
    )
    axis = res.outputs[-1][:, : spec.steps]  # (n, steps, 3)
    bias = c.antagonistic_bias_pa
    channels = quadrant.channels_from_axes(axis, targets[:, None, :], bias)
    return np.clip(np.round(channels), 0, 65535).astype(np.uint16)


def _part_path(parts: Path, chunk: int) -> Path:
    return parts / f"chunk_{chunk:06d}.npy"


def _write_part(parts: Path, chunk: int, array: np.ndarray) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".chunk_{chunk:06d}.", suffix=".npy", dir=parts)
    with os.fdopen(fd, "wb") as f:
        np.save(f, array)
    os.replace(tmp, _part_path(parts, chunk))


def _read_part(parts: Path, chunk: int, n: int, steps: int):
    try:
        a = np.load(_part_path(parts, chunk))
    except (OSError, ValueError):
        return None
    return a if a.shape == (n, steps, 5) and a.dtype == np.uint16 else None


def _chunk_task(spec, chunk, targets):
    return chunk, build_chunk(spec, chunk, targets)


def build_database(
    spec: BuildSpec,
    out: Path,
    *,
    workers: int = 2,
    executor: str = "process",
    resume: bool = False,
    progress=None,
    scheduler: str | None = None,
) -> dict:
    """Build (or finish) the database at ``out``; returns build statistics."""
    validate_spec(spec)
    out = Path(out)
    parts = out.with_name(out.name + ".parts")
    spec_file = parts / "spec.json"
    if parts.exists():
        same = spec_file.is_file() and json.loads(spec_file.read_text()).get("spec_hash") == spec.spec_hash()
        if resume and not same:
            raise InputError(f"{parts} belongs to a build with other settings; delete it or drop --resume")
        if not resume:
            shutil.rmtree(parts)
    parts.mkdir(parents=True, exist_ok=True)
    spec_file.write_text(json.dumps({"spec_hash": spec.spec_hash(), "settings": spec.settings()}, indent=1))
    t0 = time.perf_counter()
    reach = reachable_mask(spec)
    pts = spec.points()
    targets = pts[reach]
    ranges = chunk_ranges(len(targets), spec.chunk_size)
    done = {k for k, (a, b) in enumerate(ranges) if _read_part(parts, k, b - a, spec.steps) is not None}
    todo = [k for k in range(len(ranges)) if k not in done]
    finished_points = sum(ranges[k][1] - ranges[k][0] for k in done)
    if progress is not None:
        progress(finished_points, len(targets))
    if todo:
        if executor == "process":
            _run_process_pool(spec, targets, ranges, todo, parts, workers, progress, finished_points)
        elif executor == "dask":
            _run_dask(spec, targets, ranges, todo, parts, workers, progress, finished_points, scheduler)
        else:
            raise InputError(f"--executor must be 'process' or 'dask', got {executor!r}")
    lo, shape = spec.grid()
    data = np.zeros((len(pts), spec.steps, 5), dtype=np.uint16)
    flat_reach = np.nonzero(reach)[0]
    for k, (a, b) in enumerate(ranges):
        part = _read_part(parts, k, b - a, spec.steps)
        if part is None:
            raise RuntimeError(f"chunk {k} missing after the build")
        data[flat_reach[a:b]] = part
    header = {
        "grid": {"origin_index": lo.tolist(), "shape": shape.tolist(), "spacing_m": spec.spacing_m},
        "channels": ["pea", "b1", "b2", "b3", "b4"],
        "step_period_s": spec.controller.period_s,
        "step_offset_s": spec.controller.offset_s,
        "build": spec.settings(),
        "params": spec.params(),
        "params_hash": spec.params_hash(),
        "counts": {"total": int(len(pts)), "reachable": int(reach.sum())},
    }
    from softarm_drake.knowledgebase.store import write_store

    write_store(out, header, reach.astype(np.uint8), data)
    shutil.rmtree(parts, ignore_errors=True)
    return {
        "points": int(len(pts)),
        "reachable": int(reach.sum()),
        "chunks": len(ranges),
        "chunks_resumed": len(done),
        "wall_time_s": time.perf_counter() - t0,
    }


#: BLAS/OpenMP thread-count variables. One worker per core is the parallelism;
#: a multi-threaded BLAS inside each worker oversubscribes the cores (spinning
#: OpenBLAS threads tripled the CPU time of a build on 2 cores). Dask's
#: nanny sets the same variables for its workers.
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


@contextlib.contextmanager
def _single_threaded_children():
    """Spawned children inherit the environment at start: set the thread
    counts to 1 for them, and restore the parent's afterwards."""
    saved = {v: os.environ.get(v) for v in _THREAD_VARS}
    os.environ.update({v: "1" for v in _THREAD_VARS})
    try:
        yield
    finally:
        for v, old in saved.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old


def _exit_with_parent() -> None:
    """Worker initializer: a worker ends when the build process does, even
    when that is killed with SIGKILL (which no Python handler sees). Linux:
    the kernel sends the worker SIGKILL when its parent dies (prctl
    PR_SET_PDEATHSIG); elsewhere a thread checks the parent once a second."""
    import ctypes
    import signal
    import sys
    import threading

    parent = os.getppid()
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) == 0:  # PR_SET_PDEATHSIG
            if os.getppid() != parent:  # the parent died before prctl took effect
                os._exit(1)
            return

    def watch():
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _run_process_pool(spec, targets, ranges, todo, parts, workers, progress, finished):
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = mp.get_context("spawn")  # no forked copies of Drake/BLAS state
    with (
        _single_threaded_children(),
        ProcessPoolExecutor(
            max_workers=max(1, workers), mp_context=ctx, initializer=_exit_with_parent
        ) as pool,
    ):
        futures = [pool.submit(_chunk_task, spec, k, targets[ranges[k][0] : ranges[k][1]]) for k in todo]
        try:
            for fut in as_completed(futures):
                k, array = fut.result()
                _write_part(parts, k, array)
                finished += len(array)
                if progress is not None:
                    progress(finished, len(targets))
        except BaseException:
            for f in futures:
                f.cancel()
            raise


def _run_dask(spec, targets, ranges, todo, parts, workers, progress, finished, scheduler):
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        import dask

        # the cluster's scratch space with the build's own parts (removed with them),
        # not dask's default ``dask-scratch-space`` left in the system's temporary directory
        with dask.config.set({"temporary-directory": str(parts / "dask-scratch")}):
            cluster = LocalCluster(
                n_workers=max(1, workers), threads_per_worker=1, processes=True, dashboard_address=None
            )
        client = Client(cluster)
    try:
        futures = [
            client.submit(_chunk_task, spec, k, targets[ranges[k][0] : ranges[k][1]], pure=False)
            for k in todo
        ]
        for fut in as_completed(futures):
            k, array = fut.result()
            _write_part(parts, k, array)
            finished += len(array)
            if progress is not None:
                progress(finished, len(targets))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
