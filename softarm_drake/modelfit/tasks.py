"""A fit's independent parts run side by side on the machine's cores
(``docs/model_fit.md``, "Candidates side by side").

A fit is a tree of least-squares solves, many of them independent: the two
starts of the chambers' stage, the structure with and without hysteresis,
the refinements of :func:`softarm_drake.modelfit.fit.refine` and the
learnt corrections on each. The compiled simulation kernel releases the
GIL, so two such solves in two threads overlap one's Python (the
optimiser's linear algebra, the stability wall's eigenvalues) with the
other's kernel.

Usage: inside ``with side_by_side(workers):``, :func:`spawn` starts a
call on a free worker and returns its :class:`Task`; ``task.result()``
waits for it. Outside (or with one worker) a task is deferred and runs in
the thread that asks for its result, so the sequential fit is the same
code and gives the same figures: each task is a pure function of its
inputs, whichever thread runs it.

Why not ``concurrent.futures.ThreadPoolExecutor`` (hand-written here, a
hundred lines): a fit's tasks wait on each other at any depth (a candidate's
stage waits on its two starts while it is itself a task), and some are
speculative, started before it is known whether they are needed and
cancelled when they are not. An executor queues a task until a worker is
free and lets a worker block on a task still queued behind it (a deadlock
with two workers and three levels); it cannot stop a running call. Here:

- a task that waits on a task no worker has taken runs it in its own
  thread, so waiting never deadlocks;
- a task that waits on a running one lends its place to the queue while it
  waits, so no core idles while there is work (at most ``workers`` tasks
  run at once);
- :meth:`Task.cancel` drops a queued task, and a running one (with the
  tasks it started) raises :class:`Cancelled` at its next
  :func:`check_cancelled`, which the fit's solver calls at every residual
  evaluation.
"""

from __future__ import annotations

import contextlib
import threading

#: a task's states
_QUEUED, _RUNNING, _DONE = "queued", "running", "done"


class Cancelled(Exception):
    """The task was cancelled (:meth:`Task.cancel`) before it finished."""


_local = threading.local()  # .task: the task this thread is running, if any
_scheduler = None  # the active :class:`_Scheduler` of :func:`side_by_side`, if any
_scheduler_lock = threading.Lock()


def _current():
    return getattr(_local, "task", None)


def check_cancelled() -> None:
    """Raise :class:`Cancelled` if the task this thread runs, or a task it
    was started by, has been cancelled; nothing outside a task."""
    task = _current()
    if task is not None and task._ancestor_cancelled():
        raise Cancelled(task.name)


class Task:
    """One call, ``fn(*args, **kwargs)``, run once by a worker or by the
    first thread that asks for its :meth:`result`."""

    def __init__(self, name: str, fn, args, kwargs, scheduler):
        self.name, self._fn, self._args, self._kwargs = name, fn, args, kwargs
        self.parent = _current()  # cancelling a task cancels the tasks it started
        self._scheduler = scheduler
        self._state = _QUEUED
        self._cancelled = False
        self._value = self._error = None

    def _ancestor_cancelled(self) -> bool:
        task = self
        while task is not None:
            if task._cancelled:
                return True
            task = task.parent
        return False

    def _run(self) -> None:  # the state is _RUNNING, set by whoever took it
        outer, _local.task = _current(), self
        try:
            check_cancelled()
            self._value = self._fn(*self._args, **self._kwargs)
        except Exception as exc:  # stored, raised again by result()
            self._error = exc
        except BaseException as exc:  # Ctrl-C, an exit: also to whoever runs it now
            self._error = exc
            raise
        finally:
            _local.task = outer
            self._finish()

    def _finish(self) -> None:
        self._state = _DONE
        self._fn = self._args = self._kwargs = None  # let its inputs go
        if self._scheduler is not None:
            self._scheduler.notify(self)

    def result(self):
        """The call's value (its exception raised again); :class:`Cancelled`
        if it was cancelled first. A task no worker has taken yet runs here
        when the caller is itself a task (or there is no block); the block's
        own thread waits for a worker."""
        if self._scheduler is None:
            if self._state == _QUEUED:
                self._state = _RUNNING
                self._run()
        else:
            self._scheduler.wait_for(self)
        if self._error is not None:
            raise self._error
        return self._value

    def cancel(self) -> None:
        """Drop the task if no one has taken it; stop it (and the tasks it
        started) at its next :func:`check_cancelled` if it runs; nothing if
        it has finished."""
        if self._state == _DONE:
            return
        if self._scheduler is not None:
            self._scheduler.cancel(self)
        else:
            self._cancelled = True
            if self._state == _QUEUED:
                self._error = Cancelled(self.name)
                self._finish()


class _Scheduler:
    """At most ``workers`` tasks running at once, on threads of its own. A
    task that waits on one another thread runs lends its place while it
    waits (the pool starts a thread if none is idle, as Java's ForkJoinPool
    compensates a blocked worker), and takes it back when it resumes. The
    thread that opened the block is not a worker: it only waits, so it is
    never caught running a long task it did not ask for when the one it
    waits on is done (a speculative candidate that is then cancelled)."""

    def __init__(self, workers: int):
        self._workers = workers
        self._cond = threading.Condition()
        self._queue: list[Task] = []
        self._live: set[Task] = set()  # submitted and not finished
        self._running = 0  # threads running a task and not waiting on another
        self._idle = 0  # pool threads waiting for a task (or just started)
        self._threads: list[threading.Thread] = []
        self._closed = False

    def _wake(self) -> None:
        """(lock held) a queued task and a free place: an idle thread takes it,
        or a new one if none is idle."""
        self._cond.notify_all()
        if self._queue and self._running < self._workers and self._idle == 0 and not self._closed:
            t = threading.Thread(target=self._work, name=f"fit-worker-{len(self._threads)}", daemon=True)
            self._idle += 1
            self._threads.append(t)
            t.start()

    def submit(self, task: Task) -> None:
        with self._cond:
            self._queue.append(task)
            self._live.add(task)
            self._wake()

    def notify(self, task: Task) -> None:
        with self._cond:
            self._live.discard(task)
            self._cond.notify_all()

    def _take(self, task: Task | None = None) -> Task | None:
        """(lock held) ``task`` if still queued, else the oldest queued task; a
        queued task whose starter was cancelled is finished as cancelled."""
        while True:
            if task is not None:
                pick = task if task._state == _QUEUED else None
            else:
                pick = self._queue[0] if self._queue else None
            if pick is None:
                return None
            self._queue.remove(pick)
            if pick._ancestor_cancelled():
                self._drop(pick)
                if task is not None:
                    return None
                continue
            pick._state = _RUNNING
            return pick

    def _work(self) -> None:
        with self._cond:
            while True:
                task = self._take() if self._running < self._workers else None
                if task is None:
                    if self._closed:
                        self._idle -= 1
                        return
                    self._cond.wait()
                    continue
                self._idle -= 1
                self._running += 1
                self._wake()  # more queued, and a place free: another thread
                self._cond.release()
                try:
                    task._run()
                finally:
                    self._cond.acquire()
                    self._running -= 1
                    self._idle += 1
                    self._wake()

    def wait_for(self, task: Task) -> None:
        worker = _current() is not None  # a task's thread: it holds a place
        with self._cond:
            mine = self._take(task) if worker else None
            if mine is None:
                if task._state == _DONE:
                    return
                if worker:  # lend the place while waiting
                    self._running -= 1
                    self._wake()
                while task._state != _DONE:
                    self._cond.wait()
                if worker:
                    self._running += 1
                return
        mine._run()  # waited on before anyone took it: here, in the waiting task's place

    def cancel(self, task: Task) -> None:
        with self._cond:
            task._cancelled = True
            if task._state == _QUEUED:
                self._queue.remove(task)
                self._drop(task)
            self._cond.notify_all()

    def _drop(self, task: Task) -> None:
        """(lock held) finish a task taken off the queue unrun, as cancelled."""
        task._error = Cancelled(task.name)
        task._state = _DONE
        task._fn = task._args = task._kwargs = None
        self._live.discard(task)
        self._cond.notify_all()

    def close(self) -> None:
        """Cancel what is left (queued or running) and wait for the workers."""
        with self._cond:
            for task in self._live:  # a running one stops at its next check
                task._cancelled = True
            for task in list(self._queue):
                self._queue.remove(task)
                self._drop(task)
            self._closed = True
            self._cond.notify_all()
            threads = list(self._threads)
        for t in threads:
            t.join()


def spawn(name: str, fn, *args, **kwargs) -> Task:
    """``fn(*args, **kwargs)`` as a :class:`Task`: started on a free worker of
    the active :func:`side_by_side`, deferred to its :meth:`Task.result`
    outside one."""
    task = Task(name, fn, args, kwargs, _scheduler)
    if _scheduler is not None:
        _scheduler.submit(task)
    return task


@contextlib.contextmanager
def side_by_side(workers: int):
    """Run :func:`spawn`'s tasks on ``workers`` threads (this one included)
    until the block ends; nested blocks use the outer one's. On leaving,
    tasks not finished are cancelled (a speculative candidate no one needed,
    or all of them when the block raised) and the workers are joined."""
    global _scheduler
    with _scheduler_lock:
        outer = _scheduler is not None or workers <= 1
        if not outer:
            _scheduler = _Scheduler(workers)
        active = _scheduler
    try:
        yield
    finally:
        if not outer:
            with _scheduler_lock:
                _scheduler = None
            active.close()


def labelled(progress):
    """``progress`` (a ``progress(text)`` or None) with each line prefixed by
    the name of the task the calling thread runs (``[hysteresis] stage 1/3:
    ...``): candidates side by side write their stages in turn."""
    if progress is None:
        return None

    def say(text: str) -> None:
        task = _current()
        progress(f"[{task.name}] {text}" if task is not None else text)

    return say


def running_tasks() -> bool:
    """Is a :func:`side_by_side` block active (tasks may run concurrently)?"""
    return _scheduler is not None
