"""User-facing errors and the exit codes every command uses
(the command skeleton, :mod:`softarm_drake.cli`, maps them).

Exit codes: 0 success, 1 a valid request that has no solution (e.g. no path),
2 bad input (the message names what is wrong; nothing is written), 3 a fault
during a run (e.g. the arm vented).
"""

EXIT_OK = 0
EXIT_NO_SOLUTION = 1
EXIT_INPUT = 2
EXIT_FAULT = 3


class InputError(ValueError):
    """Bad user input: the message names what is wrong. Exit code 2."""


class NoSolutionError(RuntimeError):
    """A well-formed request that has no answer (exit code 1)."""


def require_positive(section, names, prefix: str, *, allow_zero: bool = False) -> None:
    """Raise ``ValueError("<prefix>.<name> must be > 0, got <value>")`` (or
    ``>= 0`` with ``allow_zero``) for the first of ``section``'s fields
    ``names`` that is not a finite number in range: the config sections'
    shared check."""
    import math

    for name in names:
        v = getattr(section, name)
        if not (math.isfinite(v) and (v >= 0 if allow_zero else v > 0)):
            raise ValueError(f"{prefix}.{name} must be {'>=' if allow_zero else '>'} 0, got {v!r}")
