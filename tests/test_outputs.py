"""All-or-nothing outputs (``softarm_drake.io.outputs``): what a writer
killed without a word leaves beside its output is cleaned up by the next
write, and a writer still running is left alone."""

import os
import signal
import subprocess
import sys
import textwrap

import pytest

from softarm_drake.io.outputs import atomic_output_dir, atomic_write_file, sweep_stale


def dead_pid() -> int:
    """The id of a process that has ended."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_what_a_killed_writer_left_is_removed_and_a_running_writers_is_not(tmp_path, capsys):
    out = tmp_path / "run"
    gone = dead_pid()
    (tmp_path / f".run.tmp-{gone}-abc123").mkdir()
    (tmp_path / f".run.tmp-{gone}-abc123" / "summary.json").write_text("{")  # half-written
    (tmp_path / f".run.trash-{gone}").mkdir()
    with subprocess.Popen(
        [sys.executable, "-c", "import sys; sys.stdin.read()"], stdin=subprocess.PIPE
    ) as alive:
        (tmp_path / f".run.tmp-{alive.pid}-def456").mkdir()
        (tmp_path / ".run.tmp-notapid").mkdir()  # not one of ours: left alone
        (tmp_path / f".other.tmp-{gone}-abc123").mkdir()  # another output's: left alone
        with atomic_output_dir(out) as d:
            (d / "summary.json").write_text("{}")
        names = sorted(p.name for p in tmp_path.iterdir())
        alive.stdin.close()
    assert names == sorted(
        ["run", f".run.tmp-{alive.pid}-def456", ".run.tmp-notapid", f".other.tmp-{gone}-abc123"]
    )
    assert (out / "summary.json").read_text() == "{}"
    err = capsys.readouterr().err
    assert f"removed {tmp_path / f'.run.tmp-{gone}-abc123'}" in err and f"process {gone}" in err
    assert "no longer running" in err


def test_the_result_a_killed_writer_had_moved_aside_stands_again(tmp_path):
    out = tmp_path / "run"
    gone = dead_pid()
    aside = tmp_path / f".run.old-{gone}"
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
        assert len(left) == 1 and left[0].startswith(f".{out.name}.tmp-{child.pid}-")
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
