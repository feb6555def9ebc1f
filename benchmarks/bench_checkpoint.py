"""What the excitation experiment's checkpoint costs (``docs/model_fit.md``,
"An interrupted experiment").

    .venv/bin/python benchmarks/bench_checkpoint.py [--scenario cosserat_arm] [--out out/bench_checkpoint]
    .venv/bin/python benchmarks/bench_checkpoint.py --lcm   # over LCM, the rod behind the rig emulator

Runs ``fit_arm experiment`` in this process and times each checkpoint's two
parts: taking the rows so far inside the run's step (``in_step``:
:func:`softarm_drake.modelfit.experiment.record_so_far` with the station's
``truth_so_far``), then on the writer's thread building the record
(``build``: over LCM the rig's telemetry assembled) and writing
``OUT.partial/`` (``write``: ``_save_part``). Writes
``bench_checkpoint.json`` into ``--out``.

Not a test: times depend on the machine.
"""

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="cosserat_arm", help="the simulated station's scenario")
    ap.add_argument("--lcm", action="store_true", help="over LCM: the rod behind the rig emulator")
    ap.add_argument("--out", type=Path, default=REPO / "out" / "bench_checkpoint")
    args = ap.parse_args()

    from softarm_drake import fit_arm
    from softarm_drake.modelfit import experiment as ex

    timed = {"in_step": [], "build": [], "write": []}
    take, save = ex.record_so_far, fit_arm._save_part

    def take_timed(*a, **k):
        t = time.perf_counter()
        build = take(*a, **k)
        timed["in_step"].append((time.perf_counter() - t, 0))

        def build_timed():
            t = time.perf_counter()
            rec = build()
            timed["build"].append((time.perf_counter() - t, len(rec.t)))
            return rec

        return build_timed

    def save_timed(*a, **k):
        t = time.perf_counter()
        out = save(*a, **k)
        timed["write"].append((time.perf_counter() - t, 0))
        return out

    ex.record_so_far, fit_arm._save_part = take_timed, save_timed
    run = args.out / "experiment"
    for old in (run, run.with_name("experiment.partial")):
        subprocess.run(["rm", "-rf", str(old)], check=True)
    lenient = "{rig: {link_timeout_s: 10.0}}"
    emulator = None
    if args.lcm:
        url = "udpm://239.255.76.67:7745?ttl=0"
        emulator = subprocess.Popen(
            [sys.executable, "-m", "softarm_drake.rig_emulator", "--scenario", "rig_emulator_cosserat"]
            + ["--scenario-text", lenient, "--lcm-url", url, "--trials", "1", "--out", str(args.out / "emu")],
            stdout=subprocess.DEVNULL,
        )
        argv = ["experiment", "--scenario", "rig", "--scenario-text", lenient, "--lcm-url", url]
    else:
        argv = ["experiment", "--scenario", args.scenario]
    try:
        code = fit_arm.main([*argv, "--out", str(run), "--quiet"])
    finally:
        if emulator is not None:
            emulator.wait(timeout=120)
    summary = {"station": "rig over LCM" if args.lcm else "sim", "exit_code": code}
    for k, rows in timed.items():
        s = np.array([r[0] for r in rows]) * 1e3
        summary[k] = {"checkpoints": len(rows), "median_ms": float(np.median(s)), "max_ms": float(s.max())}
    summary["rows_at_last"] = timed["build"][-1][1]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_checkpoint.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    return 0 if code == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
