"""Compare PID, FOPID and MPC on one plant (``docs/identification.md``;
the comparisons themselves: :mod:`softarm_drake.comparison.compare`).

python -m softarm_drake.compare_controllers [--plant paper|finger|identified|arm]
                                            [--reference PA] [--out DIR]
"""

import math
import sys
import time
from pathlib import Path

from softarm_drake import cli
from softarm_drake.errors import EXIT_OK, InputError
from softarm_drake.io.outputs import atomic_output_dir

EXAMPLES = """\
  python -m softarm_drake.compare_controllers --plant finger    # identify, tune, run on the rig
  python -m softarm_drake.compare_controllers --plant finger --reference 20000 --criterion IAE
  python -m softarm_drake.compare_controllers --plant paper     # the paper's tables beside ours
  python -m softarm_drake.compare_controllers --plant identified --model out/sysid/sysid.json
  python -m softarm_drake.compare_controllers --plant arm       # PID+ILC, PID, FOPID, MPC on the arm

--reference: finger and identified: the target deformation is the steady one at this pressure (Pa);
paper: the step amplitude in G's units (default 1); arm: not used (the control test's target).
"""


def build_parser():
    p = cli.parser(
        "compare_controllers",
        "Step-response comparison of PID, FOPID and MPC (ISE, IAE, ITAE, RMSE, rise, settling, "
        "overshoot), with stability margins and plots.",
        EXAMPLES,
    )
    p.add_argument("--plant", choices=("paper", "finger", "identified", "arm"), default="finger")
    p.add_argument("--reference", type=float, help="see below (Pa; paper: step amplitude)")
    cli.add_scenario(
        p, "finger_actuator", help="finger scenario (finger, identified): a file or built-in name"
    )
    p.add_argument("--model", type=Path, default=Path("out/sysid/sysid.json"), help="sysid.json (identified)")
    p.add_argument(
        "--method",
        choices=("arx", "armax", "oe", "bj"),
        help="model of sysid.json (default: the best linear model that did not fail)",
    )
    p.add_argument(
        "--criterion", choices=("ISE", "IAE", "ITAE"), help="tuning criterion (default: scenario's)"
    )
    p.add_argument("--duration", type=float, help="step-response length in s")
    p.add_argument(
        "--tune",
        action="store_true",
        help="arm: retune the pid and fopid scenarios' gains on the linearised station first (--criterion)",
    )
    cli.add_outputs(p, "out/compare")
    return p


@cli.command(build_parser)
def main(args) -> int:
    if args.tune and args.criterion is None:
        args.criterion = "ITAE"
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(f"--duration must be > 0 s, got {args.duration}")

    def log(msg):
        if not args.quiet:
            print(msg, file=sys.stderr)

    from softarm_drake.comparison.compare import compare_arm, compare_on_model, compare_paper, write_report

    t0 = time.perf_counter()
    if args.plant in ("finger", "identified"):
        from softarm_drake.finger.scenario import load_finger_scenario

        scenario = load_finger_scenario(cli.resolve_file("scenario", args.scenario), cli.scenario_text(args))
        rows, runs, info, loops_l = compare_on_model(args.plant, scenario, args, log)
    elif args.plant == "paper":
        rows, runs, info, loops_l = compare_paper(args, log)
    else:
        rows, runs, info, loops_l = compare_arm(args, log)
    info["wall_time_s"] = time.perf_counter() - t0
    with atomic_output_dir(args.out) as out:
        write_report(out, args.plant, rows, runs, info, loops_l)
    print((Path(args.out) / "compare.md").read_text() if not args.quiet else "", end="")
    print(f"wrote {args.out}/compare.json, compare.md and plots")
    return EXIT_OK


if __name__ == "__main__":
    cli.run(main)
