"""All-or-nothing outputs (``softarm_drake.io.outputs``): what a writer
killed without a word leaves beside its output is cleaned up by the next
write, and a writer still running is left alone."""

import os
import signal
import subprocess
import sys
import textwrap

import pytest

from softarm_drake.io import outputs
from softarm_drake.io.outputs import atomic_output_dir, atomic_write_file, sweep_stale

#: this machine as the temporary siblings name it (``PID@HOST``)
HOST = outputs._host()


def dead_pid() -> int:
    """The id of a process that has ended."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_what_a_killed_writer_left_is_removed_and_a_running_writers_is_not(tmp_path, capsys):
    out = tmp_path / "run"
    gone = dead_pid()
    half = f".run.tmp-{gone}@{HOST}-abc123"
    (tmp_path / half).mkdir()
    (tmp_path / half / "summary.json").write_text("{")  # half-written
    (tmp_path / f".run.trash-{gone}@{HOST}").mkdir()
    with subprocess.Popen(
        [sys.executable, "-c", "import sys; sys.stdin.read()"], stdin=subprocess.PIPE
    ) as alive:
        left = [
            f".run.tmp-{alive.pid}@{HOST}-def456",  # a writer still running
            f".run.tmp-{gone}@another_host-abc123",  # another machine's (a network share)
            ".run.tmp-notapid",  # not one of ours
            f".run.tmp-{gone}-abc123",  # no host: not one of ours either
            f".other.tmp-{gone}@{HOST}-abc123",  # another output's
        ]
        for name in left:
            (tmp_path / name).mkdir()
        with atomic_output_dir(out) as d:
            (d / "summary.json").write_text("{}")
        names = sorted(p.name for p in tmp_path.iterdir())
        alive.stdin.close()
    assert names == sorted(["run", *left])
    assert (out / "summary.json").read_text() == "{}"
    err = capsys.readouterr().err
    assert f"removed {tmp_path / half}" in err and f"process {gone}" in err
    assert "no longer running" in err


@pytest.mark.parametrize("named", ["pid@host", "pid (an earlier version's)"])
def test_the_result_a_killed_writer_had_moved_aside_stands_again(tmp_path, named):
    out = tmp_path / "run"
    gone = dead_pid()
    aside = tmp_path / (f".run.old-{gone}@{HOST}" if named == "pid@host" else f".run.old-{gone}")
    aside.mkdir()
    (aside / "summary.json").write_text('{"before": true}')
    assert sweep_stale(out, quiet=True) == [(aside, "restored")]
    assert (out / "summary.json").read_text() == '{"before": true}' and not aside.exists()
    # with the output there (the kill came after the second rename), the one aside is only left over
    aside.mkdir()
    assert sweep_stale(out, quiet=True) == [(aside, "removed")]
    assert out.is_dir() and not aside.exists()


@pytest.mark.parametrize("kind", ["directory", "file"])
def test_an_output_whose_writer_was_sigkilled_is_written_cleanly_by_the_next(tmp_path, kind):
    out = tmp_path / ("run" if kind == "directory" else "table.csv")
    write = (
        "with atomic_output_dir(out) as d:\n"
        "    (d / 'summary.json').write_text('{')\n"
        "    print('writing', flush=True)\n"
        "    sys.stdin.read()\n"
        if kind == "directory"
        else "import softarm_drake.io.outputs as o\n"  # the file's write held half-way
        "real = os.fdopen\n"
        "def fdopen(fd, mode):\n"
        "    f = real(fd, mode)\n"
        "    f.write('half,')\n"
        "    f.flush()\n"
        "    print('writing', flush=True)\n"
        "    sys.stdin.read()\n"
        "    return f\n"
        "o.os.fdopen = fdopen\n"
        "atomic_write_file(out, 'a,b\\n')\n"
    )
    code = (
        textwrap.dedent(
            f"""
        import os, sys
        from pathlib import Path
        from softarm_drake.io.outputs import atomic_output_dir, atomic_write_file
        out = Path({str(out)!r})
        """
        )
        + write
    )
    child = subprocess.Popen(
        [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert child.stdout.readline().strip() == "writing"  # the writer is in the middle of its write
        left = [p.name for p in tmp_path.iterdir()]
        assert len(left) == 1 and left[0].startswith(f".{out.name}.tmp-{child.pid}@{HOST}-")
        os.kill(child.pid, signal.SIGKILL)
        child.wait()
    finally:
        child.kill()
        child.wait()
    assert [p.name for p in tmp_path.iterdir()] == left  # what the kill left
    if kind == "directory":
        with atomic_output_dir(out) as d:
            (d / "summary.json").write_text("{}")
        assert (out / "summary.json").read_text() == "{}"
    else:
        atomic_write_file(out, "a,b\n")
        assert out.read_text() == "a,b\n"
    assert [p.name for p in tmp_path.iterdir()] == [out.name]


def test_a_file_write_that_fails_leaves_nothing_beside_it(tmp_path):
    with pytest.raises(TypeError):
        atomic_write_file(tmp_path / "table.csv", 3.0)  # neither bytes nor text
    assert list(tmp_path.iterdir()) == []


def test_replacing_an_output_leaves_only_the_new_one(tmp_path):
    out = tmp_path / "run"
    for k in range(2):
        with atomic_output_dir(out) as d:
            (d / "k").write_text(str(k))
    assert (out / "k").read_text() == "1" and [p.name for p in tmp_path.iterdir()] == ["run"]


def test_a_file_written_all_or_nothing_has_the_permissions_open_would_give(tmp_path):
    umask = os.umask(0)
    os.umask(umask)
    atomic_write_file(tmp_path / "table.csv", "a,b\n")
    assert (tmp_path / "table.csv").stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0600
