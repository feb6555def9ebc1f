"""softarm_drake: simulate, plan for and control pneumatic soft arms with Drake,
then run the same controller on the rig.

Frame A (the paper's frame, Drake's world frame here): origin at the mount on
top of PEA1, z pointing down along the unbent arm, x along B4-B2, y along
B1-B3. SI units throughout (m, Pa, s, rad). The package's layers and where
each capability lives: ``docs/architecture.md``.
"""

__version__ = "0.2.0"


def source_digest(package_dir) -> str:
    """A digest of every module under ``package_dir`` (name, size, mtime)."""
    import hashlib
    from pathlib import Path

    here = Path(package_dir)
    digest = hashlib.sha1()
    for path in sorted(here.rglob("*.py")):
        st = path.stat()
        digest.update(f"{path.relative_to(here)}:{st.st_size}:{st.st_mtime_ns};".encode())
    return digest.hexdigest()[:12]


def _numba_cache_dir() -> None:
    """Point numba's on-disk cache at a directory keyed by the package's sources.

    numba drops a cached kernel when *its own* source file changes, but not
    when a compiled function it calls from another module does: after an
    edit of ``arm/dynamics.py`` the open-loop kernel of ``modelfit/openloop.py``
    (which calls ``dynamics.rk4_step``) would keep running the old physics
    from its cache. Keying the cache by :func:`source_digest` makes any edit
    start a fresh cache (``docs/architecture.md``). A ``NUMBA_CACHE_DIR`` the
    user set is kept; nothing here imports numba."""
    import os
    import tempfile
    import time
    from pathlib import Path

    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    name = f"numba-{__version__}-{source_digest(Path(__file__).resolve().parent)}"
    for root in (
        Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"),
        Path(tempfile.gettempdir()),
    ):
        base = root / "softarm_drake"
        try:
            (base / name).mkdir(parents=True, exist_ok=True)
            if not os.access(base / name, os.W_OK):
                continue
            os.utime(base / name)  # in use: the pruning below goes by this time
        except OSError:
            continue
        os.environ["NUMBA_CACHE_DIR"] = str(base / name)
        for old in base.glob("numba-*"):  # caches of earlier sources, unused for a day
            try:
                if old.name != name and time.time() - old.stat().st_mtime > 86400:
                    import shutil

                    shutil.rmtree(old, ignore_errors=True)
            except OSError:
                pass
        return


_numba_cache_dir()
