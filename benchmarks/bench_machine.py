"""This machine's single-core speed, for scaling the suite's and the
benchmarks' times to another machine (README, *Set-up*):

    .venv/bin/python benchmarks/bench_machine.py

A fixed pure-Python loop (10 million additions in a ``for`` loop) and a
fixed NumPy matrix product (a 600 x 600 float64 GEMM, one thread), best of
five. A machine twice as fast halves both, and roughly the suite's time.
Not a test: the figures are the machine's.
"""

import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def python_loop() -> float:
    t0 = time.perf_counter()
    total = 0
    for i in range(10_000_000):
        total += i
    return time.perf_counter() - t0


def gemm() -> float:
    a = np.random.default_rng(0).random((600, 600))
    t0 = time.perf_counter()
    a @ a
    return time.perf_counter() - t0


def main() -> int:
    loop = min(python_loop() for _ in range(5))
    mat = min(gemm() for _ in range(5))
    print(f"python loop (10 M additions): {loop:.3f} s")
    print(f"numpy 600 x 600 GEMM, one thread: {mat * 1e3:.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
