"""The fit's candidates side by side (softarm_drake.modelfit.tasks): tasks
run concurrently, waiting never deadlocks, a cancelled task stops, and the
fit gives the same figures on one worker and on two. Every wait here is on an
event, with a generous time-out that only a broken scheduler reaches."""

import os
import subprocess
import sys
import threading

import numpy as np
import pytest

from softarm_drake.modelfit import tasks

WAIT_S = 120.0  # only a deadlock or a lost task gets here


def test_two_tasks_run_at_the_same_time():
    # each waits for the other to have started: in turn, the first would wait for ever
    a, b = threading.Event(), threading.Event()

    def meet(mine, other):
        mine.set()
        return other.wait(WAIT_S)

    with tasks.side_by_side(2):
        first = tasks.spawn("a", meet, a, b)
        second = tasks.spawn("b", meet, b, a)
        assert second.result() and first.result()


def test_waiting_on_tasks_at_any_depth_never_deadlocks_on_two_workers():
    def tree(depth):
        if depth == 0:
            return 1
        children = [tasks.spawn(f"d{depth}.{k}", tree, depth - 1) for k in range(3)]
        return sum(c.result() for c in children)

    with tasks.side_by_side(2):
        assert tasks.spawn("root", tree, 4).result() == 3**4


def test_the_thread_that_waits_is_never_caught_running_a_speculative_task():
    # the fit's structure: a speculative candidate (here: one that runs until cancelled)
    # beside the one waited on; the waiting thread must come back when its own is done
    def until_cancelled():
        while True:
            tasks.check_cancelled()
            threading.Event().wait(0.005)

    with tasks.side_by_side(2):
        for _ in range(5):  # whichever worker takes which first
            speculative = tasks.spawn("speculative", until_cancelled)
            needed = tasks.spawn("needed", sum, [1, 2])
            assert needed.result() == 3
            speculative.cancel()
            with pytest.raises(tasks.Cancelled):
                speculative.result()


def test_no_more_tasks_run_at_once_than_workers():
    lock, now, most = threading.Lock(), [0], [0]

    def counted():
        with lock:
            now[0] += 1
            most[0] = max(most[0], now[0])
        threading.Event().wait(0.002)
        with lock:
            now[0] -= 1
        return 1

    with tasks.side_by_side(2):
        assert sum(t.result() for t in [tasks.spawn(f"t{k}", counted) for k in range(12)]) == 12
    assert most[0] <= 2


def test_outside_side_by_side_a_task_runs_only_when_its_result_is_asked_for_in_that_thread():
    ran = []
    t = tasks.spawn("deferred", lambda: ran.append(threading.current_thread()) or 7)
    assert ran == []
    assert t.result() == 7 and ran == [threading.current_thread()]
    dropped = tasks.spawn("dropped", ran.append, "never")
    dropped.cancel()
    with pytest.raises(tasks.Cancelled):
        dropped.result()
    assert "never" not in ran


def test_a_running_task_cancelled_stops_at_its_next_check_with_the_tasks_it_started():
    started, children = threading.Event(), []

    def spin():
        started.set()
        while True:  # a solver's loop: one check per residual evaluation
            tasks.check_cancelled()
            threading.Event().wait(0.005)

    def parent():
        children.append(tasks.spawn("child", spin))
        spin()

    with tasks.side_by_side(2):
        p = tasks.spawn("parent", parent)  # the worker thread takes it
        assert started.wait(WAIT_S)
        p.cancel()
        with pytest.raises(tasks.Cancelled):
            p.result()
        with pytest.raises(tasks.Cancelled):  # queued or running when its parent was cancelled
            children[0].result()


def test_a_queued_task_cancelled_never_runs_and_an_error_reaches_who_waits():
    ran = []
    gate = threading.Event()
    with tasks.side_by_side(2):
        busy = tasks.spawn("busy", gate.wait, WAIT_S)  # the one worker thread takes it
        queued = tasks.spawn("queued", ran.append, "ran")
        queued.cancel()
        gate.set()
        assert busy.result()
        with pytest.raises(tasks.Cancelled):
            queued.result()

        def fail():
            raise ValueError("a candidate that cannot be fitted")

        with pytest.raises(ValueError, match="cannot be fitted"):
            tasks.spawn("fails", fail).result()
    assert ran == []


def test_leaving_the_block_cancels_what_is_left_and_joins_the_workers():
    started = threading.Event()

    def forever():
        started.set()
        while True:
            tasks.check_cancelled()
            threading.Event().wait(0.005)

    before = threading.active_count()
    with tasks.side_by_side(2):
        t = tasks.spawn("speculative", forever)
        tasks.spawn("never needed", forever)
        assert started.wait(WAIT_S)
    with pytest.raises(tasks.Cancelled):
        t.result()
    assert threading.active_count() == before and not tasks.running_tasks()


def test_progress_lines_name_the_candidate_they_come_from():
    lines = []
    say = tasks.labelled(lines.append)
    say("outside")
    tasks.spawn("hysteresis", say, "stage 1/3").result()
    assert lines == ["outside", "[hysteresis] stage 1/3"]


@pytest.mark.slow
def test_the_fit_gives_the_same_figures_on_one_worker_and_on_two():
    # an arm outside the model's family (a static map its physics cannot follow, as in
    # test_modelfit's correction test), so that the candidates run side by side
    from softarm_drake.arm.params import ArmParams
    from softarm_drake.modelfit import fit as modelfit
    from tests.test_modelfit import unfollowable_record

    rec, valves = unfollowable_record(ArmParams())
    # a few evaluations per solve (the valves are their own stage, in turn): the same flow of
    # candidates side by side, not their convergence
    one = modelfit.fit(rec, valves, ArmParams(), workers=1, max_nfev=3, valves_from_data=False)
    two = modelfit.fit(rec, valves, ArmParams(), workers=2, max_nfev=3, valves_from_data=False)
    assert [c["structure"] for c in one.structure["candidates"]] == [
        c["structure"] for c in two.structure["candidates"]
    ]
    for a, b in zip(one.structure["candidates"], two.structure["candidates"], strict=True):
        np.testing.assert_array_equal(a["holdout_rmse_m"], b["holdout_rmse_m"])
    np.testing.assert_array_equal(one.rmse_after_m, two.rmse_after_m)
    assert one.verdict == two.verdict
    assert len(one.structure["candidates"]) >= 5, one.structure["candidates"]  # the refinements ran
    assert (one.workers, two.workers) == (1, 2)


def test_where_numbas_threading_layer_is_not_thread_safe_the_fit_runs_in_turn_or_says_why():
    # workqueue, numba's fallback without OpenMP or TBB, aborts a process whose two threads
    # launch a parallel loop at once: the default is then one worker, and two are refused
    code = (
        "from softarm_drake.errors import InputError\n"
        "from softarm_drake.modelfit import fit, openloop\n"
        "print(openloop.kernel_threading_layer(), openloop.kernel_threads())\n"
        "try:\n"
        "    fit.fit(None, None, None, workers=2)\n"
        "except InputError as exc:\n"
        "    print(exc)\n"
    )
    env = {**os.environ, "NUMBA_THREADING_LAYER": "workqueue", "NUMBA_NUM_THREADS": "2"}
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    first, second = p.stdout.splitlines()[:2]
    assert first == "workqueue 1"
    assert "--workers 2: numba's threading layer here is 'workqueue'" in second and "--workers 1" in second


def test_a_process_told_to_use_one_core_fits_in_turn_by_default():
    # each of two test workers on two cores runs with NUMBA_NUM_THREADS=1 (tests/conftest.py)
    code = "from softarm_drake.modelfit import openloop\nprint(openloop.kernel_threads())\n"
    for threads, workers in (("1", "1"), ("2", "2")):
        env = {**os.environ, "NUMBA_NUM_THREADS": threads}
        p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, p.stderr
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
        expected = workers if cores >= 2 else "1"
        assert p.stdout.split() == [expected]
