"""The experiential knowledge database."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from softarm_drake.config.scenario import load_scenario
from softarm_drake.errors import InputError
from softarm_drake.knowledgebase.build import PAPER_BOX, BuildSpec, build_database
from softarm_drake.knowledgebase.store import KnowledgeStore, write_store

from .conftest import DIAGRAMS, REPO, run_module

SCENARIO = load_scenario(DIAGRAMS / "paper_control_test.yaml")


def paper_grid_store(path):
    """A store on the paper's 1 cm grid (synthetic data), for lookups."""
    spec = BuildSpec.from_scenario(SCENARIO)
    lo, shape = spec.grid()
    n = int(np.prod(shape))
    flags = np.ones(n, np.uint8)
    flags[::7] = 0
    data = np.zeros((n, 50, 5), np.uint16)
    data[:, :, 0] = np.arange(n)[:, None] % 60000
    header = {
        "grid": {"origin_index": lo.tolist(), "shape": shape.tolist(), "spacing_m": 0.01},
        "channels": ["pea", "b1", "b2", "b3", "b4"],
        "build": spec.settings(),
        "params": {},
        "params_hash": "synthetic",
        "counts": {"total": n, "reachable": int(flags.sum())},
    }
    write_store(path, header, flags, data)
    return path


def test_grid_matches_the_paper_box():
    lo, shape = BuildSpec.from_scenario(SCENARIO).grid()
    assert shape.tolist() == [41, 41, 42]  # multiples of 1 cm in X, Y ±0.202, Z 0.574..0.990
    assert np.allclose(lo * 0.01, [-0.20, -0.20, 0.58])
    assert PAPER_BOX == ((-0.202, -0.202, 0.574), (0.202, 0.202, 0.990))


def test_the_papers_lookup_example(tmp_path):
    store = KnowledgeStore(paper_grid_store(tmp_path / "k.kdb"))
    point, flat, _ = store.nearest([0.111, 0.098, 0.733])
    np.testing.assert_allclose(point, [0.110, 0.100, 0.730], atol=1e-12)
    assert store.outputs(flat)[0, 0] == flat % 60000  # the right record (O(1) index)
    proc = run_module(
        "softarm_drake.knowledge", "lookup", tmp_path / "k.kdb", "0.111", "0.098", "0.733", "--json"
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["query_m"] == [0.111, 0.098, 0.733]
    np.testing.assert_allclose(out["knowledge_point_m"], [0.110, 0.100, 0.730])
    assert out["reachable"] is bool(store.flags[flat])  # the node's own flag (the store flags every 7th off)


def test_nearest_reachable_skips_points_without_data(tmp_path):
    store = KnowledgeStore(paper_grid_store(tmp_path / "k.kdb"))
    _, flat, ok = store.nearest(store.point_of(np.array(np.unravel_index(0, store.shape))))
    assert not ok  # flags[::7] = 0
    point, flat2 = store.nearest_reachable(store.point_of(np.zeros(3)))
    assert store.flags[flat2] == 1 and np.linalg.norm(point - store.point_of(np.zeros(3))) <= 0.0101


@pytest.mark.parametrize(
    "query, message",
    [([0.5, 0.0, 0.7], "outside the database grid"), (["nan", 0.0, 0.7], "finite")],
)
def test_lookup_outside_the_grid_exits_2(tmp_path, query, message):
    paper_grid_store(tmp_path / "k.kdb")
    proc = run_module("softarm_drake.knowledge", "lookup", tmp_path / "k.kdb", *map(str, query))
    assert proc.returncode == 2 and message in proc.stderr


def test_corrupt_truncated_and_foreign_files_are_refused(tmp_path):
    good = paper_grid_store(tmp_path / "k.kdb")
    raw = bytearray(good.read_bytes())
    raw[-1000] ^= 0xFF
    (tmp_path / "corrupt.kdb").write_bytes(raw)
    (tmp_path / "short.kdb").write_bytes(good.read_bytes()[:-5000])
    (tmp_path / "foreign.kdb").write_bytes(b"PK\x03\x04" + bytes(100_000))
    for name, message in (("corrupt", "checksum mismatch"), ("short", "truncated"), ("foreign", "bad magic")):
        with pytest.raises(InputError, match=message):
            KnowledgeStore(tmp_path / f"{name}.kdb")
        proc = run_module("softarm_drake.knowledge", "info", tmp_path / f"{name}.kdb")
        assert proc.returncode == 2 and message in proc.stderr
    proc = run_module("softarm_drake.knowledge", "info", tmp_path / "missing.kdb")
    assert proc.returncode == 2 and "build it with" in proc.stderr


def _umask() -> int:
    import os

    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_a_database_built_with_other_parameters_warns(tmp_path):
    db = paper_grid_store(tmp_path / "k.kdb")  # params hash "synthetic"
    proc = run_module(
        "softarm_drake.simulate",
        "--scenario",
        DIAGRAMS / "paper_control_test_db.yaml",
        "--knowledge",
        db,
        "--trials",
        "1",
        "--duration",
        "2",
        "--out",
        tmp_path / "o",
        "--quiet",
    )
    assert proc.returncode == 0, proc.stderr
    assert "built with other plant/controller parameters" in proc.stderr
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["knowledge"]["params_hash_match"] is False


def small_spec(**kw):
    settings = dict(
        spacing_m=0.05, bounds_min=(-0.2, -0.2, 0.6), bounds_max=(0.2, 0.2, 0.95), trials=2, chunk_size=40
    )
    settings.update(kw)
    return BuildSpec.from_scenario(SCENARIO, **settings)


BUILD = [
    "softarm_drake.knowledge",
    "build",
    "--spacing",
    "0.05",
    "--bounds",
    "-0.2",
    "-0.2",
    "0.6",
    "0.2",
    "0.2",
    "0.95",
    "--trials",
    "2",
    "--chunk-size",
    "40",
    "--quiet",
]


@pytest.mark.slow
def test_an_interrupted_build_resumes_to_a_byte_identical_file(tmp_path):
    """Ctrl-C after the second chunk (raised from the progress callback, so
    exactly two chunks are on disk whatever the machine's speed): no
    database file, the two chunks kept; --resume finishes it and the file is
    byte for byte the uninterrupted build's."""
    reference = tmp_path / "ref.kdb"
    proc = run_module(*BUILD, "--out", reference)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "resumed.kdb"
    parts = tmp_path / "resumed.kdb.parts"
    chunks = []

    def interrupt_after_two(done, total):
        chunks.append(done)
        if len(chunks) == 3:  # the first call reports the start (0 done)
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        build_database(small_spec(), out, workers=1, progress=interrupt_after_two)
    assert not out.exists()
    assert len(list(parts.glob("chunk_*.npy"))) == 2
    proc = run_module(*BUILD, "--out", out, "--resume")
    assert proc.returncode == 0, proc.stderr
    assert out.read_bytes() == reference.read_bytes()
    assert not parts.exists()
    assert out.stat().st_mode & 0o044 == 0o044 & ~_umask()  # shareable, not mkstemp's 0600
    summary = json.loads(out.with_suffix(".build.json").read_text())
    assert summary["chunks_resumed"] == 2 and summary["reachable"] > 0
    assert out.with_suffix(".png").stat().st_size > 10_000
    info = KnowledgeStore(out).info()
    assert info["points_total"] == 9 * 9 * 8 and 0 < info["points_reachable"] < info["points_total"]


@pytest.mark.slow
def test_a_build_killed_at_any_moment_resumes_to_the_same_file(tmp_path):
    """kill -9 as soon as a chunk is on disk (chunks are written atomically,
    so a kill mid-write leaves no half chunk): --resume gives the
    uninterrupted build's bytes, reusing every chunk the killed build wrote."""
    reference = tmp_path / "ref.kdb"
    assert run_module(*BUILD, "--out", reference).returncode == 0
    out = tmp_path / "killed.kdb"
    parts = tmp_path / "killed.kdb.parts"
    child = subprocess.Popen(
        [sys.executable, "-m", *BUILD, "--out", str(out), "--workers", "1"],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 600  # a limit for a hung build, not a measurement
    while not list(parts.glob("chunk_*.npy")) and child.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    import psutil

    workers = psutil.Process(child.pid).children(recursive=True)
    child.send_signal(signal.SIGKILL)
    child.wait()
    kept = len(list(parts.glob("chunk_*.npy")))
    # the build's worker processes die with it (no orphans left computing or waiting)
    _, alive = psutil.wait_procs(workers, timeout=60)
    assert not alive, alive
    proc = run_module(*BUILD, "--out", out, "--resume")
    assert proc.returncode == 0, proc.stderr
    assert out.read_bytes() == reference.read_bytes()
    if kept:  # the kill came before the build finished (it may not have, on a fast machine)
        assert json.loads(out.with_suffix(".build.json").read_text())["chunks_resumed"] == kept


@pytest.mark.slow
def test_dask_local_cluster_builds_the_same_file(tmp_path):
    spec = small_spec(bounds_min=(0.0, 0.0, 0.6), bounds_max=(0.15, 0.15, 0.8), chunk_size=8)
    a, b = tmp_path / "a.kdb", tmp_path / "b.kdb"
    build_database(spec, a, workers=2, executor="process")
    build_database(spec, b, workers=2, executor="dask")
    assert a.read_bytes() == b.read_bytes()


def test_unreachable_points_hold_no_data(tmp_path):
    spec = small_spec(bounds_min=(0.15, 0.15, 0.6), bounds_max=(0.2, 0.2, 0.95), chunk_size=64)
    build_database(spec, tmp_path / "u.kdb", workers=1)
    store = KnowledgeStore(tmp_path / "u.kdb")
    assert (store.flags == 0).any()
    assert np.all(np.asarray(store.data)[store.flags == 0] == 0)
    assert np.all(np.asarray(store.data)[store.flags == 1].max(axis=(1, 2)) > 0)


TARGETS = [[0.100, 0.110, 0.670], [-0.080, 0.120, 0.700], [0.120, -0.060, 0.750], [-0.100, -0.100, 0.680]]


@pytest.mark.slow
@pytest.mark.parametrize("target", TARGETS, ids=lambda t: "_".join(f"{v:+.2f}" for v in t))
def test_seeded_trial_1_is_as_fast_as_learnt(tmp_path, target):
    """Acceptance 3: with the database, trial 1 reaches x and z within 5 s and y
    within 8 s; PID alone does not. The database is built around the target."""
    lo = [round(v - 0.01, 3) for v in target]
    hi = [round(v + 0.01, 3) for v in target]
    db = tmp_path / "k.kdb"
    proc = run_module(
        "softarm_drake.knowledge",
        "build",
        "--bounds",
        *map(str, lo + hi),
        "--out",
        db,
        "--quiet",
        "--workers",
        "1",
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr
    times = {}
    for label, scenario, extra in (
        ("seeded", "paper_control_test_db.yaml", ["--knowledge", db]),
        ("pid", "pid_only.yaml", []),
    ):
        out = tmp_path / label
        proc = run_module(
            "softarm_drake.simulate",
            "--scenario",
            DIAGRAMS / scenario,
            "--trials",
            "1",
            "--target",
            *map(str, target),
            "--out",
            out,
            "--quiet",
            *extra,
        )
        assert proc.returncode == 0, proc.stderr
        summary = json.loads((out / "summary.json").read_text())
        times[label] = [np.inf if v is None else v for v in summary["trials"][0]["reach_time_s"]]
        if label == "seeded":
            np.testing.assert_allclose(summary["knowledge"]["knowledge_point_m"], target, atol=1e-9)
    seeded, pid = times["seeded"], times["pid"]
    assert seeded[0] <= 5 and seeded[2] <= 5 and seeded[1] <= 8, seeded
    assert not (pid[0] <= 5 and pid[2] <= 5 and pid[1] <= 8), pid


def test_missing_database_exits_2_and_says_how_to_build_it(tmp_path):
    proc = run_module(
        "softarm_drake.simulate",
        "--scenario",
        DIAGRAMS / "paper_control_test_db.yaml",
        "--knowledge",
        tmp_path / "none.kdb",
        "--out",
        tmp_path / "o",
    )
    assert proc.returncode == 2
    assert "python -m softarm_drake.knowledge build" in proc.stderr
    assert not (tmp_path / "o").exists()
