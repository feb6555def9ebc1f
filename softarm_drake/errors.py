"""User-facing errors and the command-line wrapper that maps them to exit codes.

Exit codes: 0 success, 1 a valid request that has no solution (e.g. no path),
2 bad input (SPEC §12), 3 a fault during a run (e.g. the arm vented).
"""

from __future__ import annotations

import functools
import sys

EXIT_OK = 0
EXIT_NO_SOLUTION = 1
EXIT_INPUT = 2
EXIT_FAULT = 3


class InputError(ValueError):
    """Bad user input: the message names what is wrong. Exit code 2."""


class NoSolutionError(RuntimeError):
    """A well-formed request that has no answer (exit code 1)."""


def cli_main(func):
    """Decorate a ``main(argv) -> int``: InputError -> message + exit 2."""

    @functools.wraps(func)
    def wrapper(argv=None):
        try:
            return func(argv)
        except InputError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return EXIT_INPUT
        except NoSolutionError as exc:
            print(f"no solution: {exc}", file=sys.stderr)
            return EXIT_NO_SOLUTION
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            return 130

    return wrapper
