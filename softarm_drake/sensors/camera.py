"""The lab camera tracking the yellow tip ball, as Drake LeafSystems
(``docs/model.md``, ``docs/camera.md``): :class:`KinematicCamera` (the true
tip plus noise) and, in :mod:`.tip_tracker`, the ``TipTracker`` that finds
the ball in rendered or real images. Both show frames through
:class:`FrameCamera`: the same ports, timing and latency."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from softarm_drake.sensors.camera_model import CameraParams, Kinematic, capture, validate_camera_params

# discrete state layout
_COUNTER = 0
_NEW = slice(1, 6)  # x, y, z, valid, capture time
_OLD = slice(6, 11)
_SIZE = 11


class FrameCamera(LeafSystem):
    """Frames captured every ``period_s`` (at ``offset_s``), each shown from
    ``latency_s`` after its capture; until then the previous one is. A lost
    frame shows ``valid = 0`` and NaN position, never a made-up one. The
    frame counter (which seeds noise and dropouts) survives
    re-initialisation, so repeated trials see fresh noise; the frames
    themselves are cleared.

    Output ports (every subclass):

    - ``position`` (3, m): measured tip, NaN when not valid.
    - ``valid`` (1): 1 for a good frame, 0 for a lost one or before the first.
    - ``timestamp`` (1, s): capture time of the frame shown (-inf before any).

    Subclasses declare their inputs and implement :meth:`measure`.
    """

    def __init__(self, *, params: CameraParams, seed: int = 0):
        super().__init__()
        validate_camera_params(params)
        self._p = params
        self._seed = int(seed)
        init = np.zeros(_SIZE)
        init[_NEW] = [np.nan, np.nan, np.nan, 0.0, -np.inf]
        init[_OLD] = init[_NEW]
        self._xd = self.DeclareDiscreteState(init)
        self._declare_capture(params)
        self.DeclareInitializationDiscreteUpdateEvent(self._clear)
        deps = {self.time_ticket(), self.xd_ticket()}
        self.DeclareVectorOutputPort("position", 3, lambda c, o: o.SetFromVector(self._shown(c)[:3]), deps)
        self.DeclareVectorOutputPort("valid", 1, lambda c, o: o.SetAtIndex(0, self._shown(c)[3]), deps)
        self.DeclareVectorOutputPort("timestamp", 1, lambda c, o: o.SetAtIndex(0, self._shown(c)[4]), deps)

    @property
    def params(self) -> CameraParams:
        return self._p

    @property
    def seed(self) -> int:
        return self._seed

    def measure(self, context, frame_index: int, t: float) -> tuple[np.ndarray, bool]:
        """The frame captured now: (position (3,), valid)."""
        raise NotImplementedError

    def _declare_capture(self, params: CameraParams) -> None:
        """The periodic capture: a discrete update (a subclass that keeps
        more than the frame in its state declares its own)."""
        self.DeclarePeriodicDiscreteUpdateEvent(params.period_s, params.offset_s, self._capture)

    def _shown(self, context) -> np.ndarray:
        x = context.get_discrete_state(self._xd).get_value()
        new = x[_NEW]
        if new[4] + self._p.latency_s <= context.get_time() + 1e-9:
            return new
        return x[_OLD]

    def frame_count(self, context) -> int:
        """Frames captured so far (the noise stream index)."""
        return int(context.get_discrete_state(self._xd).get_value()[_COUNTER])

    def _advanced(self, context, meas, valid) -> np.ndarray:
        """The frame state after a capture of ``(meas, valid)`` now."""
        x = np.array(context.get_discrete_state(self._xd).get_value())
        x[_OLD] = x[_NEW]
        x[_NEW] = [meas[0], meas[1], meas[2], float(valid), context.get_time()]
        x[_COUNTER] += 1
        return x

    def _capture(self, context, discrete_state):
        meas, valid = self.measure(context, self.frame_count(context), context.get_time())
        discrete_state.get_mutable_vector(self._xd).SetFromVector(self._advanced(context, meas, valid))

    def _clear(self, context, discrete_state):
        x = np.array(context.get_discrete_state(self._xd).get_value())
        x[_NEW] = [np.nan, np.nan, np.nan, 0.0, -np.inf]
        x[_OLD] = x[_NEW]
        discrete_state.get_mutable_vector(self._xd).SetFromVector(x)


class KinematicCamera(FrameCamera):
    """Samples the tip at 5 Hz with noise, quantisation, dropouts and latency
    (model in :mod:`softarm_drake.sensors.camera_model`; timing in
    :class:`FrameCamera`).

    .. pydrake_system::

        name: KinematicCamera
        input_ports:
        - tip_position
        output_ports:
        - position
        - valid
        - timestamp

    - ``tip_position`` (3, m): true tip (from the plant).
    - outputs as :class:`FrameCamera`.
    """

    def __init__(self, *, params: Kinematic, seed: int = 0):
        super().__init__(params=params, seed=seed)
        self._tip = self.DeclareVectorInputPort("tip_position", 3)

    def measure(self, context, frame_index: int, t: float):
        meas, valid = capture(self._p, self._tip.Eval(context), frame_index, self._seed, t)
        return meas, bool(valid)
