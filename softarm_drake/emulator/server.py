"""The rig emulator (``docs/rig.md``): the simulated station (valves, plant,
camera; :func:`~softarm_drake.stations.sim.MakeSimStation`) behind the
rig's LCM channels, in its own process, so anyone can run the rig path
without hardware.

Protocol, per trial (channels and types in :mod:`softarm_drake.rig.messages`):

1. A valve command with ``sequence`` 0 and a new ``trial`` index starts a
   trial: the emulator homes the arm (the simulation's own re-homing, so
   trial 1 from a fresh start equals trial 1 of ``simulate``), restarts its
   trial clock and applies that command from t = 0.
2. When the camera shows frame k (t_k), the emulator publishes its ground
   truth since the last frame (true tip, configuration) on its own channel,
   a rig status (what a rig measures: chamber pressures, valve read-back)
   and then the tip measurement k.
3. Command k + 1 (computed by the controller at t_k) is applied from t_k on.
   *Lockstep*: the emulator waits for it ``publish_delay_s`` after t_k, i.e.
   before the valves' next tick, so the run equals the pure simulation.
   *Real time*: the emulator runs at wall-clock rate and applies whatever
   command is newest.
4. END_TRIAL (``utime`` = trial length): the emulator runs to that time and
   publishes the final truth and status (``final = true``) with the last
   samples. SHUTDOWN ends the emulator.

With a scene (``--scene``, or the scenario's ``tracking.scene``) the
emulator's SceneGraph holds the obstacles: a rendered camera sees them (and
loses the ball behind them), and the body monitor's true clearance goes out
with the ground truth, on the truth channel only. While it waits for a trial
it homes the arm at the scene's start (where a tracking run begins) and
declares the scene on ``SOFTARM_BENCH_SCENE`` (:mod:`softarm_drake.rig.bench`)
every :data:`DECLARE_PERIOD_S`, so a controller can check that it plans
around the obstacles that are there.

Safety on the rig side, the serial bridge's rules: a command that is out of
range (negative, above the controller's limits, not finite, unknown mode)
is counted, never applied, and vents every channel for the rest of the
trial; so does a lost command link (lockstep: no awaited command for
``rig.link_timeout_s``; real time: no command for ``rig.command_timeout_s``).
Stopping the emulator in any way (SHUTDOWN, Ctrl-C, SIGTERM, an error)
vents its valves and says why in a final status (:meth:`RigEmulator.stop`).
The status channel says why, every time.
"""

from __future__ import annotations

import dataclasses as dc
import math
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput

from softarm_drake.config.scenario import Scenario
from softarm_drake.rig import messages as m
from softarm_drake.rig.transport import LcmBus
from softarm_drake.signals import ALL_TRUTH, GROUND_TRUTH, SCENE_TRUTH
from softarm_drake.simulation.diagram import log_sinks
from softarm_drake.stations.sim import MakeSimStation
from softarm_drake.timeline import make_timeline

#: how often the emulator declares its scene while it waits for a trial (wall, s)
DECLARE_PERIOD_S = 0.2


@dc.dataclass
class EmulatorState:
    trial: int = 0
    vented: bool = False
    reason: str = ""
    pressures: tuple = (0.0,) * 5  # the command being applied (Pa)
    sequence: int = -1  # its sequence


class RigEmulatorIo(LeafSystem):
    """The emulator's side of the LCM link.

    .. pydrake_system::

        name: RigEmulatorIo
        input_ports:
        - tip_measurement
        - tip_valid
        - tip_timestamp
        - chamber_pressure
        - valve_pressure
        - true_tip
        - configuration
        - body_clearance
        output_ports:
        - pressure_command

    - station outputs (the camera and the ground truth; ``body_clearance``
      NaN when the emulator holds no scene).
    - ``pressure_command`` (5, Pa): to the station's valves; 0 when vented.

    The command applied is state, set by an event: in lockstep by the gate
    (the awaited command, by sequence), in real time by a 10 ms check (the
    newest command of the trial). Trial-control messages on the same
    channel (END_TRIAL, SHUTDOWN) and rejected commands never reach the
    valves.
    """

    def __init__(self, *, scenario: Scenario, bus: LcmBus):
        super().__init__()
        self._s = scenario
        self._rig = scenario.rig
        self._bus = bus
        c = scenario.controller
        self._limits = list(c.pressure_limit_pa)
        # frame k is shown at control update k (validate_rig_timing): one timeline for both
        self._tl = tl = make_timeline(
            scenario.simulation.time_step_s,
            scenario.camera,
            c.period_s,
            c.offset_s,
            scenario.simulation.log_period_s,
        )
        self._tip = self.DeclareVectorInputPort("tip_measurement", 3)
        self._valid = self.DeclareVectorInputPort("tip_valid", 1)
        self._stamp = self.DeclareVectorInputPort("tip_timestamp", 1)
        self._truth = {s.name: self.DeclareVectorInputPort(s.name, s.size) for s in ALL_TRUTH}
        self._state = self.DeclareAbstractState(AbstractValue.Make(EmulatorState()))
        self.DeclareVectorOutputPort("pressure_command", BasicVector(5), self._calc_command)
        self.DeclarePeriodicPublishEvent(scenario.simulation.log_period_s, 0.0, self._sample)
        # frames on the log grid are published by the sampling event itself,
        # after its sample, so the order of the two is fixed
        self._frames_in_sample = (
            tl.control_offset % tl.log_period == 0 and tl.control_period % tl.log_period == 0
        )
        if not self._frames_in_sample:
            self.DeclarePeriodicPublishEvent(c.period_s, tl.control_update_time(0), self._frame)
        if self._rig.lockstep:
            self.DeclarePeriodicUnrestrictedUpdateEvent(
                c.period_s, c.offset_s + self._rig.publish_delay_s, self._gate
            )
        else:
            self.DeclarePeriodicUnrestrictedUpdateEvent(0.01, 0.0, self._watch)
        # raw subscription: every command, once
        self.received = 0
        self.rejected = 0
        self.command_sequences: dict[int, set] = {}  # trial -> sequences received (loss = gaps)
        self._missing = 0
        self.final_messages: dict[int, tuple] = {}  # trial -> its final (truth, status), for repeats
        self.duplicates: set[tuple[int, int]] = set()
        self._last_frame: tuple | None = None  # (truth, status, tip) messages of the last frame
        self.resend_final: set[int] = set()
        self.commands: dict[tuple[int, int], m.valve_command_t] = {}
        self.start_request: m.valve_command_t | None = None
        self._newest: m.valve_command_t | None = None  # the newest command (real time)
        self.end_requests: dict[int, float] = {}
        self.shutdown = False
        #: real time: the largest delay (trial time) between a command's slot
        #: on the lockstep timeline and the poll that applied it
        self.max_command_lateness_s = 0.0
        self._reject_reason = ""
        self._last_cmd_wall = time.monotonic()
        self._samples: list[tuple] = []
        self._status_seq = 0
        self.published_frames = 0
        self.trial_over = False
        bus.subscribe(self._rig.channels.valve_command, self._on_command)

    # --- raw LCM ---------------------------------------------------------------------
    def _on_command(self, data: bytes) -> None:
        msg = m.decode(m.valve_command_t, data)
        if msg is None:
            self.rejected += 1
            self._reject_reason = "undecodable valve command"
            return
        self.received += 1
        self._last_cmd_wall = time.monotonic()
        if (why := m.check_command(msg, self._limits)) and (
            msg.mode != m.MODE_PRESSURE or msg.sequence < 0 or msg.trial < 1 or not m.planned_length_ok(msg)
        ):
            # a damaged header or trial-control message: counted, never acted on (the
            # gate then misses its command and vents); a PRESSURE command with a sane
            # header but bad set-points goes on below, to be rejected at its slot
            self.rejected += 1
            self._reject_reason = f"rejected a valve command: {why}"
            return
        if msg.mode == m.MODE_SHUTDOWN:
            self.shutdown = True
            return
        if msg.mode == m.MODE_END_TRIAL:
            if msg.trial in self.final_messages:
                self.resend_final.add(msg.trial)  # our final status was lost: say it again
            self.end_requests[msg.trial] = msg.utime * 1e-6
            return
        key = (msg.trial, msg.sequence)
        if key in self.commands:
            self.duplicates.add(key)  # the controller is still waiting for our answer to it
            return
        if why:
            self.rejected += 1
            self._reject_reason = f"rejected a valve command: {why}"
        if msg.sequence == 0:
            self.start_request = msg
        if self._newest is None or (msg.trial, msg.sequence) > (self._newest.trial, self._newest.sequence):
            self._newest = msg
        self.commands[key] = msg
        self.command_sequences.setdefault(msg.trial, set()).add(msg.sequence)

    # --- trial control ---------------------------------------------------------------
    def begin(self, context, trial: int, first) -> None:
        """Start ``trial`` applying ``first`` (its sequence-0 command)."""
        st = context.get_mutable_abstract_state(int(self._state)).get_mutable_value()
        st.trial, st.vented, st.reason = int(trial), False, ""
        st.pressures, st.sequence = self._accepted(first), 0
        self._samples.clear()
        self._reject_reason = ""
        self.trial_over = False
        # only this trial's commands from its start on (a new run reuses trial numbers)
        self.commands = {(trial, 0): first}
        self.command_sequences[trial] = {0}
        self._last_frame = None
        self._last_cmd_wall = time.monotonic()

    def commands_missing(self) -> int:
        """Valve commands never received: gaps in the sequence numbers of
        the trials served (counted at each trial's end)."""
        return self._missing

    def _count_missing(self, trial: int) -> None:
        q = self.command_sequences.get(trial, set())
        self._missing += max(q) + 1 - len(q) if q else 0

    def state(self, context) -> EmulatorState:
        return context.get_abstract_state(int(self._state)).get_value()

    def _accepted(self, msg) -> tuple:
        if msg.mode == m.MODE_PRESSURE and not m.check_command(msg, self._limits):
            return tuple(float(p) for p in msg.pressure_pa)
        return (0.0,) * 5

    def _apply(self, state, msg) -> None:
        st = state.get_mutable_abstract_state(int(self._state)).get_mutable_value()
        st.pressures, st.sequence = self._accepted(msg), int(msg.sequence)

    # --- events ------------------------------------------------------------------------
    def _vent(self, state, reason: str) -> None:
        st = state.get_mutable_abstract_state(int(self._state)).get_mutable_value()
        if not st.vented:
            st.vented, st.reason = True, reason

    def _gate(self, context, state) -> None:
        st = self.state(context)
        if st.vented or self.trial_over:
            return
        k = self._tl.nearest_control_update(context.get_time())
        want = (st.trial, k + 1)
        deadline = time.monotonic() + self._rig.link_timeout_s
        self.duplicates.clear()
        while (
            want not in self.commands
            and st.trial not in self.end_requests
            and not self.shutdown
            and time.monotonic() < deadline
        ):
            self._bus.poll(5)
            if (st.trial, k) in self.duplicates and self._last_frame is not None:
                # the controller repeats command k: it never got frame k; say it again
                self._send(*self._last_frame)
                self.duplicates.clear()
        if want in self.commands or st.trial in self.end_requests:
            if want in self.commands:
                self._apply(state, self.commands[want])
            if self._reject_reason:
                self._vent(state, self._reject_reason)
            return
        self._vent(
            state, f"lost command link: no valve command {want[1]} within {self._rig.link_timeout_s:g} s"
        )
        self.trial_over = True

    def _watch(self, context, state) -> None:
        self._bus.poll(0)  # real time: what has come since the last check (every 10 ms)
        st = self.state(context)
        if st.vented:
            return
        msg = self._newest  # the newest command (real time)
        if (
            msg is not None
            and msg.trial == st.trial
            and msg.mode in (m.MODE_PRESSURE, m.MODE_VENT)
            and msg.sequence > st.sequence
        ):
            self._apply(state, msg)
            if msg.sequence >= 1:  # how late (trial time) it took effect against the lockstep timeline
                due = self._tl.control_update_time(msg.sequence - 1) + self._rig.publish_delay_s
                self.max_command_lateness_s = max(self.max_command_lateness_s, context.get_time() - due)
        if self._reject_reason:
            self._vent(state, self._reject_reason)
        elif time.monotonic() - self._last_cmd_wall > self._rig.command_timeout_s:
            self._vent(state, f"lost command link: no valve command for {self._rig.command_timeout_s:g} s")

    def _sample(self, context) -> None:
        t = context.get_time()
        self._samples.append((t, *(np.array(self._truth[s.name].Eval(context)) for s in ALL_TRUTH)))
        if self._frames_in_sample and self._tl.is_control_tick(round(t / self._tl.h)):
            self._frame(context)

    def _frame(self, context) -> None:
        t = context.get_time()
        truth, status = self._telemetry(context, final=False)
        msg = m.tip_measurement_t()
        msg.utime = m.to_utime(t)
        msg.trial = self.state(context).trial
        msg.sequence = self._tl.nearest_control_update(t)
        msg.valid = bool(self._valid.Eval(context)[0] > 0.5)
        msg.capture_time_s = float(self._stamp.Eval(context)[0])
        msg.position_m = [float(v) for v in self._tip.Eval(context)]
        msg.wall_utime = m.wall_utime()
        self._last_frame = (truth, status, msg)
        self._send(truth, status, msg)
        self.published_frames += 1

    def _send(self, truth, status, tip=None) -> None:
        """Truth, then status, then the frame: the controller has the
        telemetry when the frame that releases its update arrives."""
        ch = self._rig.channels
        self._bus.publish(ch.emulator_truth, truth.encode())
        self._bus.publish(ch.rig_status, status.encode())
        if tip is not None:
            self._bus.publish(ch.tip_measurement, tip.encode())

    def _telemetry(self, context, *, final: bool, t_end: float = math.inf):
        """(truth, status) of the samples since the last frame (up to ``t_end``)."""
        st = self.state(context)
        rows = [r for r in self._samples if r[0] <= t_end + 1e-9]
        self._samples = []
        samples = {"t_s": [r[0] for r in rows]}
        for i, s in enumerate(ALL_TRUTH, start=1):
            samples[s.name] = np.array([r[i] for r in rows]).reshape(-1, s.size)
        t_s = context.get_time() if math.isinf(t_end) else t_end
        truth = m.make_truth(t_s=t_s, trial=st.trial, sequence=self._status_seq, final=final, samples=samples)
        status = m.make_status(
            t_s=t_s,
            trial=st.trial,
            sequence=self._status_seq,
            state=m.STATE_VENTED if st.vented else m.STATE_OK,
            reason=st.reason,
            final=final,
            samples=samples,
            received=self.received,
            rejected=self.rejected,
        )
        self._status_seq += 1
        if final:
            self.final_messages = {st.trial: (truth, status)}
        return truth, status

    def publish_final(self, context, t_end: float) -> None:
        self._send(*self._telemetry(context, final=True, t_end=t_end))
        self._count_missing(self.state(context).trial)

    def repeat_finals(self) -> None:
        for trial in list(self.resend_final):
            if trial in self.final_messages:
                self._send(*self.final_messages[trial])
        self.resend_final.clear()

    def _calc_command(self, context, output) -> None:
        st = self.state(context)
        output.SetFromVector(np.zeros(5) if st.vented else np.asarray(st.pressures, dtype=float))


class RigEmulator:
    """The emulator process's Diagram and its serving loop.

    ``bus``: its :class:`~softarm_drake.rig.transport.LcmBus` (default: one
    from ``scenario.rig.lcm``); a run log (:class:`~softarm_drake.rig.runlog.RunLog`)
    attaches to it. ``scene``: the obstacle scene it holds (a loaded
    :class:`~softarm_drake.planning.scene.Scene`; None: none). ``live_view``:
    also log what a live view shows (the commands applied, the camera's tip;
    :func:`~softarm_drake.viz.rerun_view.emulator_reader` reads them)."""

    def __init__(
        self, scenario: Scenario, *, bus: LcmBus | None = None, log=print, scene=None, live_view: bool = False
    ):
        if scene is not None:  # a tracking run starts at the scene's start: the arm homes there
            scenario = dc.replace(scenario, task=dc.replace(scenario.task, start_m=list(scene.start)))
        self.scenario = scenario
        self.log = log
        self.bus = bus or LcmBus(scenario.rig.lcm)
        builder = DiagramBuilder()
        setup = None
        self._declaration = None
        if scene is not None:
            from softarm_drake.planning.scene import obstacles_digest, scene_yaml
            from softarm_drake.simulation.obstacles import scene_setup_for

            setup = scene_setup_for(scene)
            self._declaration = m.make_scene(
                name=scene.name, digest=obstacles_digest(scene), yaml=scene_yaml(scene)
            )
        self.station = MakeSimStation(scenario, export_truth=True, scene_setup=setup)
        station = builder.AddNamedSystem("station", self.station.diagram)
        io = builder.AddNamedSystem("rig_io", RigEmulatorIo(scenario=scenario, bus=self.bus))
        for name in ("tip_measurement", "tip_valid", "tip_timestamp") + tuple(s.name for s in GROUND_TRUTH):
            builder.Connect(station.GetOutputPort(name), io.GetInputPort(name))
        for s in SCENE_TRUTH:
            if scene is not None:
                builder.Connect(station.GetOutputPort(s.name), io.GetInputPort(s.name))
            else:
                from pydrake.systems.primitives import ConstantVectorSource

                none = builder.AddNamedSystem(f"no_{s.name}", ConstantVectorSource(np.full(s.size, np.nan)))
                builder.Connect(none.get_output_port(), io.GetInputPort(s.name))
        builder.Connect(io.GetOutputPort("pressure_command"), station.GetInputPort("pressure_command"))
        if live_view:  # what a live view shows besides the truth: the commands applied, the camera's tip
            period = scenario.simulation.log_period_s
            LogVectorOutput(io.GetOutputPort("pressure_command"), builder, period).set_name("command_log")
            LogVectorOutput(station.GetOutputPort("tip_measurement"), builder, period).set_name(
                "measured_tip_log"
            )
        self.diagram = builder.Build()
        self.diagram.set_name("rig_emulator")
        self.io = io
        self.trials_served = 0
        #: the rendered camera's frames per outcome over the trials served (empty: kinematic)
        self.camera_frames: dict = {}
        #: per rendered camera, its views that showed no ball over the trials served:
        #: ``hidden`` (the true tip is in the picture: an obstacle or the arm covers it) and
        #: ``out_of_view``
        self.views_without_ball: dict = {}
        self._trial = None  # the trial being served (None between trials)
        #: a live view (:class:`~softarm_drake.viz.rerun_view.LiveView`) fed as trials run (None: none)
        self.view = None
        self._run_s = 0.0  # the served trials' lengths so far (the view's run clock)
        self._new_simulator()

    def stop(self, reason: str) -> None:
        """Vent and say why: the valves to 0 Pa and a final status (VENTED,
        ``reason``) for the trial being served, if any."""
        if self._trial is None:
            return
        context = self.simulator.get_mutable_context()
        io_ctx = self.io.GetMyMutableContextFromRoot(context)
        st = io_ctx.get_mutable_abstract_state(int(self.io._state)).get_mutable_value()
        st.vented, st.reason = True, st.reason or f"emulator stopped: {reason}"
        self.io.publish_final(io_ctx, context.get_time())
        self.log(f"trial {self._trial}: vented, {st.reason}")
        self._trial = None

    def _end_view(self, context, trial: int, t_end: float) -> None:
        from softarm_drake.viz import run_signals as rs

        self.view.finish_trial(context)
        st = self.io.state(self.io.GetMyContextFromRoot(context))
        events = [rs.Event(t_end, rs.ERROR, f"rig vented: {st.reason}")] if st.vented else []
        events.append(rs.Event(t_end, rs.INFO, f"trial {trial} ended at {t_end:.2f} s"))
        self.view.session.events(trial, self._run_s, events)
        self._run_s += t_end

    def _new_simulator(self) -> None:
        self.simulator = Simulator(self.diagram)
        self.simulator.set_target_realtime_rate(0.0 if self.scenario.rig.lockstep else 1.0)

    def serve(self, *, max_trials: int | None = None, idle_timeout_s: float | None = None) -> int:
        """Serve trials until SHUTDOWN (returns 0), ``max_trials`` or an idle
        timeout (no trial start for that long; returns 0)."""
        io = self.io
        last = 0
        idle0 = time.monotonic()
        declared = -math.inf
        while True:
            while io.start_request is None or io.start_request.trial == last:
                if io.shutdown:
                    return 0
                if idle_timeout_s is not None and time.monotonic() - idle0 > idle_timeout_s:
                    return 0
                if self._declaration is not None and time.monotonic() - declared >= DECLARE_PERIOD_S:
                    self.declare_scene()
                    declared = time.monotonic()
                self.bus.poll(20)
                io.repeat_finals()
            start = io.start_request
            trial = start.trial
            if trial == 1 and self.trials_served:
                self._new_simulator()  # a new run: fresh camera noise stream, as a fresh simulate
            context = self.simulator.get_mutable_context()
            context.SetTime(0.0)  # Initialize re-homes the arm (its initialization events)
            for logger in log_sinks(self.diagram):  # each trial's logs on their own (trial clock)
                logger.FindMutableLog(context).Clear()
            io.begin(io.GetMyMutableContextFromRoot(context), trial, start)
            self.simulator.Initialize()
            self.log(f"trial {trial}: started")
            self._trial = trial
            if self.view is not None:
                if trial == 1:
                    self._run_s = 0.0
                self.view.begin_trial(trial, self._run_s)
            t_end = self._run_trial(context, trial)
            io.publish_final(io.GetMyContextFromRoot(context), t_end)
            self._trial = None
            if self.view is not None:
                self._end_view(context, trial, t_end)
            st = io.state(io.GetMyContextFromRoot(context))
            self.log(
                f"trial {trial}: ended at {t_end:.2f} s"
                + (f" (VENTED: {st.reason})" if st.vented else "")
                + f"; commands received {io.received}, rejected {io.rejected}"
            )
            self.trials_served += 1
            cam = self.station.camera_diagnostics(context, trial)
            if cam is not None:
                for k, v in cam["counts"].items():
                    self.camera_frames[k] = self.camera_frames.get(k, 0) + v
                self._count_views_without_ball(context, cam["records"])
            last = trial
            idle0 = time.monotonic()
            if max_trials is not None and self.trials_served >= max_trials:
                self._linger(1.0)  # answer a repeated END_TRIAL if our final status was lost
                return 0

    def _count_views_without_ball(self, context, records) -> None:
        """Sort each view that found no ball by where the true tip was then:
        inside the camera's picture (hidden) or not (out of view)."""
        truth = self.station.ground_truth(context)
        cams = {c.name: c for c in self.station.cameras or []}
        for record in records:
            k = int(np.argmin(np.abs(truth.t - record.t))) if len(truth.t) else -1
            for view in record.views:
                counts = self.views_without_ball.setdefault(view["camera"], {"hidden": 0, "out_of_view": 0})
                if view["candidates"] != 0:
                    continue
                cal = cams.get(view["camera"])
                inside = False
                if cal is not None and k >= 0 and np.all(np.isfinite(truth["true_tip"][k])):
                    tip = truth["true_tip"][k]
                    u, v = cal.project(tip)[0]
                    inside = cal.to_camera(tip)[2] > 0 and 0 <= u < cal.width and 0 <= v < cal.height
                counts["hidden" if inside else "out_of_view"] += 1

    def declare_scene(self) -> None:
        """Say on the bench-scene channel which obstacles this bench holds."""
        if self._declaration is not None:
            self._declaration.wall_utime = m.wall_utime()
            self.bus.publish(self.scenario.rig.channels.bench_scene, self._declaration.encode())

    def _linger(self, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end and not self.io.shutdown:
            self.bus.poll(20)
            self.io.repeat_finals()

    def _wait_for_end(self, trial: int) -> None:
        io = self.io
        deadline = time.monotonic() + self.scenario.rig.link_timeout_s
        while trial not in io.end_requests and not io.shutdown and time.monotonic() < deadline:
            if io.start_request is not None and io.start_request.trial != trial:
                return
            self.bus.poll(5)
        if trial not in io.end_requests and not io.shutdown:
            io.trial_over = True

    def _run_trial(self, context, trial: int) -> float:
        io = self.io
        step = self.scenario.controller.period_s
        while True:
            if trial in io.end_requests:
                t_end = io.end_requests[trial]
                if context.get_time() < t_end:
                    self.simulator.AdvanceTo(t_end)
                return t_end
            if io.shutdown or io.trial_over:
                return context.get_time()
            if io.start_request is not None and io.start_request.trial != trial:
                return context.get_time()  # the controller moved on
            t_next = (math.floor(context.get_time() / step + 1e-9) + 1) * step  # on the grid, no drift
            planned = io.start_request.trial_end_s if io.start_request is not None else 0.0
            if planned > 0:
                if context.get_time() >= planned - 1e-12:
                    # the planned end: wait for END_TRIAL (its final telemetry) without
                    # simulating past it, as Simulator.AdvanceTo(T) in the simulation
                    self._wait_for_end(trial)
                    continue
                t_next = min(t_next, planned)
            self.simulator.AdvanceTo(t_next)
            if self.view is not None:
                self.view.update(context)
            if not self.scenario.rig.lockstep:
                self.bus.poll(0)
