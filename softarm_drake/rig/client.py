"""The controller side of the rig link, as the trial runner sees it
(:func:`softarm_drake.simulation.trials.trial_hooks`): start each trial on
the rig, send the first command, end the trial and collect the rig's
telemetry."""

import time

import numpy as np

from softarm_drake.rig import messages as m


class RigTrials:
    """Trial hooks for ``station: rig`` (the counterpart of
    :class:`~softarm_drake.simulation.trials.SimTrials`).

    Re-homing is the rig's job: the first command of a trial (sequence 0, a
    new trial index) tells it to home and restart its trial clock; a rig
    emulator does it exactly as the simulation does. After ``AdvanceTo`` an
    END_TRIAL command (its ``utime`` the trial length) asks for the final
    telemetry, which the runner then reads as the trial's ground truth.
    """

    def __init__(self, ad, scenario):
        self.ad, self.scenario = ad, scenario
        self.parts = ad.parts
        self.link = ad.parts.link

    def _ctx(self, system, context):
        return system.GetMyContextFromRoot(context)

    def start_trial(self, context, trial: int) -> None:
        self.link.start_trial(self.link.GetMyMutableContextFromRoot(context), trial)

    def after_initialize(self, context, trial: int) -> None:
        # the command in force from t = 0 (the controller's initial output):
        # the rig homes and starts the trial when it arrives
        pub = self.parts.command_publisher
        pub.ForcedPublish(self._ctx(pub, context))

    def end_trial(self, context, trial: int, t_end: float) -> dict:
        lcm = self.parts.lcm
        msg = m.make_command(
            t_s=t_end,
            trial=trial,
            sequence=-1,
            measurement_sequence=-1,
            pressures=np.zeros(5),
            mode=m.MODE_END_TRIAL,
        )
        lcm.Publish(self.scenario.rig.channels.valve_command, msg.encode())
        if not self.link.fault(self.link.GetMyContextFromRoot(context)):
            timeout = self.scenario.rig.link_timeout_s
            # UDP keeps no promise: repeat END_TRIAL until the final status (its answer) comes
            got = False
            deadline = time.monotonic() + timeout
            while not got and time.monotonic() < deadline:
                got = self.link.wait_for_final_status(trial, min(0.2, max(deadline - time.monotonic(), 0.0)))
                if not got:
                    lcm.Publish(self.scenario.rig.channels.valve_command, msg.encode())
            if not got:
                self.link.latch_external(
                    self.link.GetMyMutableContextFromRoot(context),
                    f"lost link: no final rig status of trial {trial} within {timeout:g} s",
                )
        # on the controller's log grid (the same period as the rig's
        # telemetry), NaN where telemetry never arrived (a lost link)
        grid = self.ad.loggers["command_log"].FindLog(context).sample_times()
        out = {}
        for name, (t, data) in self.link.truth_logs(trial, t_end).items():
            full = np.full((len(grid), data.shape[1]), np.nan)
            idx = np.searchsorted(grid, t - 1e-9)
            ok = (idx < len(grid)) & (np.abs(grid[np.minimum(idx, len(grid) - 1)] - t) < 1e-6)
            full[idx[ok]] = data[ok]
            out[name] = (grid.copy(), full)
        return out

    def link_fault(self, context) -> str:
        return self.link.fault(self.link.GetMyContextFromRoot(context))

    def finish(self, context) -> None:
        msg = m.make_command(
            t_s=0.0,
            trial=0,
            sequence=-1,
            measurement_sequence=-1,
            pressures=np.zeros(5),
            mode=m.MODE_SHUTDOWN,
        )
        self.parts.lcm.Publish(self.scenario.rig.channels.valve_command, msg.encode())
