"""``python -m softarm_drake``: the commands this package offers."""

import sys

COMMANDS = (
    ("simulate", "run the arm Diagram on a scenario (default: the paper's 30-trial control test)"),
    (
        "plan",
        "obstacle-avoiding tip paths: the paper's A*, optimal A*, OMPL; 'plan compare' benchmarks them",
    ),
    (
        "knowledge",
        "the experiential knowledge database: build (resumable, process pool or Dask), info, lookup",
    ),
    (
        "sysid",
        "ARX / ARMAX / OE / Box-Jenkins / Hammerstein identification from a t,u,y CSV or the finger rig",
    ),
    (
        "compare_controllers",
        "PID vs FOPID vs MPC step responses: the paper's G(s), the finger rig, an identified model, the arm",
    ),
    (
        "fit_arm",
        "fit the arm model to a real arm: an excitation experiment through the station, then the fit",
    ),
    (
        "camera",
        "the tip camera: calibrate (OpenCV), locate the tip in images, serve measurements to the rig",
    ),
    (
        "rig_emulator",
        "the rig (valves, plant, camera) behind its LCM channels, for simulate --scenario diagrams/rig.yaml",
    ),
    (
        "serial_bridge",
        "LCM <-> the valve MCU over serial: framed protocol with CRC-16, command watchdog, fail-safe vent",
    ),
    (
        "replay",
        "a rig run's LCM log: rebuild its summary and plots, --rerun the controller on it, --csv",
    ),
)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    lines = [
        "usage: python -m softarm_drake.<command> [options]   (each has --help)",
        "",
        "commands:",
    ]
    width = max(len(name) for name, _ in COMMANDS)
    lines += [f"  {name:<{width}}  {text}" for name, text in COMMANDS]
    print("\n".join(lines))
    if argv and argv[0] not in ("-h", "--help"):
        print(
            f"\nerror: unknown command {argv[0]!r}; run python -m softarm_drake.<command>",
            file=sys.stderr,
        )
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
