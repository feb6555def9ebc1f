"""Knowledge-database figures: build rate, batch vs Drake speed,
lookup time, and seeded trial 1 against PID alone on five targets.

    .venv/bin/python benchmarks/bench_knowledge.py [--db out/knowledge.kdb] [--build]

``--build`` (re)builds the full default database first (about 3.5 min on
2 cores) and times it; otherwise the build figures are read from the
build's own summary (``FILE.build.json``). Writes ``knowledge.json`` and
prints a table. Not a test: figures depend on the machine.
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from softarm_drake.config.scenario import load_scenario  # noqa: E402
from softarm_drake.knowledgebase.build import BuildSpec, build_chunk, reachable_mask  # noqa: E402
from softarm_drake.knowledgebase.store import KnowledgeStore  # noqa: E402
from softarm_drake.simulation.diagram import build_diagram  # noqa: E402
from softarm_drake.simulation.trials import run_trials  # noqa: E402

#: the paper's target, three others, and the paper's off-grid lookup example
TARGETS = [
    [0.100, 0.110, 0.670],
    [-0.080, 0.120, 0.700],
    [0.120, -0.060, 0.750],
    [-0.100, -0.100, 0.680],
    [0.111, 0.098, 0.733],
]


def simulate(*args) -> dict:
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "softarm_drake.simulate", "--quiet", "--out", d, *map(str, args)]
        proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
        if proc.returncode != 0:
            raise SystemExit(proc.stderr)
        return json.loads((Path(d) / "summary.json").read_text())


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--db", type=Path, default=REPO / "out" / "knowledge.kdb")
    p.add_argument("--build", action="store_true", help="rebuild the full database and time it")
    p.add_argument("--out", type=Path, default=REPO / "out" / "benchmarks")
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    figures = {}

    if args.build:
        cmd = [sys.executable, "-m", "softarm_drake.knowledge", "build", "--quiet", "--out", str(args.db)]
        t0 = time.perf_counter()
        subprocess.run(cmd, cwd=REPO, check=True)
        figures["build_command_wall_s"] = time.perf_counter() - t0
    summary_file = args.db.with_suffix(".build.json")
    if not summary_file.is_file():
        raise SystemExit(f"{summary_file} not found: run with --build (or build the database first)")
    built = json.loads(summary_file.read_text())
    figures.update(
        build_wall_s=built["wall_time_s"],
        build_points_per_s=built["points_per_second"],
        file_bytes=built["file_bytes"],
        file_MiB=built["file_bytes"] / 2**20,
    )

    # Batch simulator vs Drake Diagram: arm-trial-seconds per wall second.
    scenario = load_scenario(REPO / "diagrams" / "paper_control_test.yaml")
    spec = BuildSpec.from_scenario(scenario)
    targets = spec.points()[reachable_mask(spec)][:2048]
    build_chunk(spec, 0, targets[:4])  # compile the kernels first
    t0 = time.perf_counter()
    build_chunk(spec, 0, targets)
    batch_wall = time.perf_counter() - t0
    batch_rate = len(targets) * spec.trials * spec.trial_duration_s / batch_wall
    ad = build_diagram(scenario)
    result = run_trials(ad, scenario)
    drake_rate = result.simulated_time_s / result.wall_time_s
    figures.update(
        batch_chunk_points=len(targets),
        batch_chunk_wall_s=batch_wall,
        batch_trial_s_per_wall_s=batch_rate,
        drake_trial_s_per_wall_s=drake_rate,
        batch_over_drake=batch_rate / drake_rate,
    )

    store = KnowledgeStore(args.db)
    q = np.array([0.111, 0.098, 0.733])
    figures["lookup_nearest_us"] = (
        min(timeit.repeat(lambda: store.nearest(q), number=2000, repeat=3)) / 2000 * 1e6
    )
    figures["lookup_nearest_reachable_us"] = (
        min(timeit.repeat(lambda: store.nearest_reachable(q), number=2000, repeat=3)) / 2000 * 1e6
    )
    t0 = time.perf_counter()
    KnowledgeStore(args.db)
    figures["open_and_verify_s"] = time.perf_counter() - t0

    rows = []
    for target in TARGETS:
        seeded = simulate(
            "--scenario",
            "diagrams/paper_control_test_db.yaml",
            "--knowledge",
            args.db,
            "--trials",
            1,
            "--target",
            *target,
        )
        pid = simulate("--scenario", "diagrams/pid_only.yaml", "--trials", 1, "--target", *target)
        rows.append(
            {
                "target_m": target,
                "knowledge_point_m": seeded["knowledge"]["knowledge_point_m"],
                "seeded_reach_s": seeded["trials"][0]["reach_time_s"],
                "seeded_rmse_mm": [1e3 * v for v in seeded["trials"][0]["rmse_m"]],
                "pid_reach_s": pid["trials"][0]["reach_time_s"],
                "pid_rmse_mm": [1e3 * v for v in pid["trials"][0]["rmse_m"]],
            }
        )
    figures["seeded_trial_1"] = rows
    (args.out / "knowledge.json").write_text(json.dumps(figures, indent=2) + "\n")
    for k, v in figures.items():
        if isinstance(v, float):
            print(f"{k:32s} {v:12.3f}")
        elif isinstance(v, int):
            print(f"{k:32s} {v:12d}")

    def fmt(v):
        return " / ".join("never" if x is None else f"{x:.1f}" for x in v)

    print("\ntarget (m)              | knowledge point      | seeded reach x/y/z (s) | PID reach x/y/z (s)")
    for r in rows:
        print(
            f"{r['target_m']!s:24s}| {r['knowledge_point_m']!s:21s}| "
            f"{fmt(r['seeded_reach_s']):23s}| {fmt(r['pid_reach_s'])}"
        )


if __name__ == "__main__":
    main()
