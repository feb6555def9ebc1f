"""OMPL planners on the same validity checker (``docs/planning.md``), ompl 2.x wheels.

The state space is R^3 (the tip, metres, the scene's planning box). The
validity checker and the motion validator are the planning checker
(``checker``: auto | analytic | drake, :func:`checkers.make_checker`): with
the analytic one, the compiled kernel is called directly; with the Drake
one, a state is one query and a motion's samples are one batch. Motions are
checked at tip steps of at most the scene's motion resolution (1 mm), never
at OMPL's default 1 % resolution (at which BIT* and PRM* paths clipped alert
regions).

Each planner runs in its own forked process (:func:`run_isolated`): a
planner that crashes (AORRTC segfaults on mm-scale coordinates and on
re-solving without ``clear()``) is reported as ``crashed`` and the rest go
on. Every solve uses a fresh planner and ``SimpleSetup.clear()``.

Per run: time to first solution (a solve whose cost threshold any path
meets, so anytime planners stop at their first path), then a full solve for
the time limit (raw path), simplified with OMPL's PathSimplifier; validity
checks count the kernel's point checks.
"""

import faulthandler
import math
import multiprocessing as mp
import os
import time
import traceback

import numpy as np

from softarm_drake.planning import kernel
from softarm_drake.planning.checkers import AnalyticChecker, make_checker

#: CLI name -> OMPL class (the first seven are required by ``docs/planning.md``)
PLANNERS = {
    "rrtconnect": "RRTConnect",
    "rrtstar": "RRTstar",
    "informedrrtstar": "InformedRRTstar",
    "bitstar": "BITstar",
    "prmstar": "PRMstar",
    "fmt": "FMT",
    "bfmt": "BFMT",
    "aorrtc": "AORRTC",
    "sorrtstar": "SORRTstar",
    "rrt": "RRT",
    "prm": "PRM",
    "kpiece": "KPIECE1",
    "bkpiece": "BKPIECE1",
    "lbkpiece": "LBKPIECE1",
}
REQUIRED = ("rrtconnect", "rrtstar", "informedrrtstar", "bitstar", "prmstar", "fmt", "bfmt")


def _setup(scene, checker, ob, og):
    space = ob.RealVectorStateSpace(3)
    bounds = ob.RealVectorBounds(3)
    for i in range(3):
        bounds.setLow(i, float(scene.bounds_min[i]))
        bounds.setHigh(i, float(scene.bounds_max[i]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    counter = {"checks": 0}
    if isinstance(checker, AnalyticChecker):  # the compiled kernel, no Python in between
        args = (checker.bmin, checker.bmax, checker.caps, checker.reach)
        res = checker.resolution

        def valid(state):
            counter["checks"] += 1
            return kernel.point_status(state[0], state[1], state[2], *args) == kernel.VALID

        def motion(s1, s2):
            code, n = kernel.motion_status(s1[0], s1[1], s1[2], s2[0], s2[1], s2[2], res, *args)
            counter["checks"] += n
            return code == kernel.VALID
    else:

        def valid(state):
            counter["checks"] += 1
            return int(checker.status(np.array([state[0], state[1], state[2]]))[0]) == kernel.VALID

        def motion(s1, s2):
            before = checker.checks
            code = checker.motion_status([s1[0], s1[1], s1[2]], [s2[0], s2[1], s2[2]])
            counter["checks"] += checker.checks - before
            return code == kernel.VALID

    ss.setStateValidityChecker(valid)
    si = ss.getSpaceInformation()

    class KernelMotionValidator(ob.MotionValidator):
        def checkMotion(self, s1, s2, *args):
            return motion(s1, s2)

    validator = KernelMotionValidator(si)
    si.setMotionValidator(validator)
    start, goal = space.allocState(), space.allocState()
    for i in range(3):
        start[i] = float(scene.start[i])
        goal[i] = float(scene.goal[i])
    ss.setStartAndGoalStates(start, goal)
    return ss, si, counter, validator


def _states(path) -> np.ndarray:
    return np.array([[path.getState(i)[j] for j in range(3)] for i in range(path.getStateCount())])


def run_once(
    scene,
    planner: str,
    seed: int,
    time_limit: float,
    phase: str,
    checker: str = "auto",
    max_checks: int | None = None,
) -> dict:
    """One seeded run of one planner in this process. ``phase`` "first":
    stop at the first solution (any path meets the cost threshold), report
    its time; "full": plan for the whole time limit and simplify the path.
    OMPL seeds once per process, so each phase runs in its own process.

    ``max_checks``: end planning after this many validity checks instead of
    after ``time_limit`` (which then only guards against a hang). A seeded
    run with a check budget does the same work on any machine, however
    fast or loaded: the tests use it; benchmarks and ``plan`` keep the time
    limit, which is what a user sets."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LogLevel.LOG_ERROR)
    ou.RNG.setSeed(int(seed) + 1)  # OMPL refuses seed 0 (it substitutes 1)
    ss, si, counter, _mv = _setup(scene, make_checker(scene, checker, batch=32), ob, og)
    obj = ob.PathLengthOptimizationObjective(si)
    if phase == "first":
        obj.setCostThreshold(ob.Cost(math.inf))
    ss.setOptimizationObjective(obj)
    ss.setPlanner(getattr(og, PLANNERS[planner])(si))
    t0 = time.perf_counter()
    if max_checks:
        budget = int(max_checks)
        by_checks = ob.PlannerTerminationCondition(lambda: counter["checks"] >= budget)
        guard = ob.timedPlannerTerminationCondition(float(time_limit))
        status = ss.solve(ob.plannerOrTerminationCondition(by_checks, guard))
    else:
        status = ss.solve(float(time_limit))
    elapsed = time.perf_counter() - t0
    out = {
        "planner": planner,
        "seed": seed,
        "phase": phase,
        "crashed": False,
        "error": None,
        "status": str(status),
        "success": bool(ss.haveExactSolutionPath()),
        "planning_time_s": elapsed,
        "validity_checks": counter["checks"],
        "termination": f"{int(max_checks)} validity checks" if max_checks else f"{time_limit:g} s",
    }
    if out["success"] and phase == "full":
        path = ss.getSolutionPath()
        out["raw_waypoints"] = _states(path).tolist()
        t1 = time.perf_counter()
        og.PathSimplifier(si).simplifyMax(path)
        out["simplification_time_s"] = time.perf_counter() - t1
        out["waypoints"] = _states(path).tolist()
    ss.clear()
    return out


def _child(conn, scene, planner, seed, time_limit, phase, checker, max_checks):
    faulthandler.disable()  # the parent reports crashes; no Python dump on the terminal
    try:
        result = run_once(scene, planner, seed, time_limit, phase, checker, max_checks)
    except Exception as exc:  # a Python-level failure is reported, not fatal
        result = {
            "planner": planner,
            "seed": seed,
            "phase": phase,
            "crashed": True,
            "success": False,
            "error": f"{type(exc).__name__}: {exc}",
            "trace": traceback.format_exc(),
        }
    conn.send(result)
    conn.close()
    os._exit(0)  # skip interpreter teardown (nanobind's leak report)


def _run_job(ctx, scene, planner, seed, time_limit, phase, timeout, checker, max_checks=None):
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(
        target=_child, args=(child, scene, planner, seed, time_limit, phase, checker, max_checks), daemon=True
    )
    proc.start()
    child.close()
    result = None
    if parent.poll(timeout):
        try:
            result = parent.recv()
        except EOFError:
            result = None
    if result is None:
        proc.kill()
    proc.join(timeout=10)
    if result is not None:
        return result
    code = proc.exitcode
    if code is None or code == -9:
        why = f"hung beyond {timeout:.0f} s"
    elif code < 0:
        why = f"killed by signal {-code}"
    else:
        why = f"exit code {code}"
    return {
        "planner": planner,
        "seed": seed,
        "phase": phase,
        "crashed": True,
        "success": False,
        "error": f"planner process {why}",
    }


def run_isolated(
    scene, planner: str, seeds, time_limit: float, checker: str = "auto", max_checks: int | None = None
) -> list[dict]:
    """Every seed of ``planner``, each phase in its own forked process: a
    crash (signal, abort, hang) is recorded as ``crashed`` and the rest go on.
    Returns one merged record per seed. ``max_checks``: see :func:`run_once`."""
    ctx = mp.get_context("fork")
    warm = make_checker(scene, checker, batch=1)  # load the compiled kernels before forking
    warm.motion_status(scene.start, scene.start)
    timeout = 4 * time_limit + 30
    out = []
    for seed in seeds:
        first = _run_job(ctx, scene, planner, seed, time_limit, "first", timeout, checker, max_checks)
        full = _run_job(ctx, scene, planner, seed, time_limit, "full", timeout, checker, max_checks)
        rec = dict(full)
        rec["crashed"] = bool(first.get("crashed") or full.get("crashed"))
        rec["error"] = full.get("error") or first.get("error")
        rec["time_to_first_solution_s"] = first["planning_time_s"] if first.get("success") else None
        rec["first_solution_found"] = bool(first.get("success"))
        out.append(rec)
    return out
