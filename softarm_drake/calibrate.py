"""The old name of the arm-model fit: ``python -m softarm_drake.fit_arm``.

The arm-model fit and the camera calibration used to share the verb
"calibrate" (``calibrate fit`` vs ``camera calibrate``). The arm model is now
*fitted* (``fit_arm experiment`` / ``fit_arm fit``, ``docs/model_fit.md``);
only cameras are *calibrated* (``camera calibrate``). This module only says so,
with exit code 2, so that an old script fails with the new command named.
"""

import sys

from softarm_drake.errors import EXIT_INPUT


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else list(argv)
    print(
        "error: the arm-model fit is now  python -m softarm_drake.fit_arm "
        + (" ".join(args) if args else "experiment|fit")
        + "  (docs/model_fit.md); camera intrinsics:  python -m softarm_drake.camera calibrate",
        file=sys.stderr,
    )
    return EXIT_INPUT


if __name__ == "__main__":
    sys.exit(main())
