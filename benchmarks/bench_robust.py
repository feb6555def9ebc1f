"""The robust learning's figures (``docs/control.md``, *Robustness*):

    .venv/bin/python benchmarks/bench_robust.py [--out out/bench_robust.json]

* the tolerated multiplicative model error W(f) per axis of the control
  test's default design, without and with the Q filter (the docs' table);
* what the controller computes between trials and when: the learning design
  (lifted model, factorisation, operator norm; at a trial's start) and the
  end-of-trial update through the supervisor (in the last control slot).

Not a test: the times depend on the machine.
"""

import argparse
import dataclasses as dc
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from softarm_drake.arm.params import ArmParams, derive_model  # noqa: E402
from softarm_drake.controllers import lifted_model as lm  # noqa: E402
from softarm_drake.controllers import pid_ilc_law as law  # noqa: E402
from softarm_drake.controllers.settings import PidIlcParams  # noqa: E402
from softarm_drake.valves.proportional import ValveParams, pressure_resolution  # noqa: E402

FREQS = [0.05, 0.2, 0.5, 0.8, 1.2, 1.6, 2.0, 2.5]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/bench_robust.json")
    args = ap.parse_args(argv)
    base = dc.replace(PidIlcParams(), output_resolution_pa=pressure_resolution(ValveParams()))
    model = derive_model(ArmParams())
    start, target = np.array([[0.0, 0.0, 0.604]]), np.array([[0.100, 0.110, 0.670]])
    n = 150
    result = {"freqs_hz": FREQS, "tolerated": {}}
    for cut in (0.0, base.ilc.q_cutoff_hz):
        c = dc.replace(base, ilc=dc.replace(base.ilc, q_cutoff_hz=cut))
        t0 = time.perf_counter()
        d = lm.design(model, ValveParams(), c, 0.025, start, target, n)
        design_s = time.perf_counter() - t0
        w = lm.tolerated_uncertainty(d, c, np.array(FREQS))[0]
        key = f"q_cutoff_{cut:g}_hz"
        result["tolerated"][key] = {"xyz"[i]: w[i].tolist() for i in range(3)}
        result[f"design_s_{key}"] = design_s
        result[f"contraction_{key}"] = float(d.contraction[0])
        print(f"Q cut-off {cut:g} Hz: design {design_s * 1e3:.0f} ms, contraction {d.contraction[0]:.3f}")
        print("  f (Hz): " + " | ".join(f"{f:g}" for f in FREQS))
        for i, axis in enumerate("xyz"):
            print(f"  W {axis}:   " + " | ".join(f"{v:.3g}" for v in w[i]))
    records = np.zeros((1, n, 6))
    records[0, :, 0:3] = 0.001
    memory = np.zeros((1, n, 3))
    reps = 200
    t0 = time.perf_counter()
    for _ in range(reps):
        new = law.learning_update(base, records, memory, d, target, np.array([1]))
        law.chatter(new)
        law.trial_rmse(records)
    update_ms = (time.perf_counter() - t0) / reps * 1e3
    result["end_of_trial_update_ms"] = update_ms
    print(f"end-of-trial update with the supervisor's checks: {update_ms:.2f} ms (the slot is 200 ms)")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
