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
