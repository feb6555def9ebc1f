"""The scene a bench declares (``SOFTARM_BENCH_SCENE``, ``docs/rig.md``):
which obstacles the rig holds, so that a tracking run can compare them with
the ones it plans around before anything moves.

A rig may declare nothing (a real rig whose operator registered no scene);
the rig emulator declares the scene it holds while it waits for a trial.
The controller listens for a short while (``rig.scene_wait_s``) before it
plans (:func:`listen_for_scene`).
"""

from __future__ import annotations

import time

from softarm_drake.rig import messages as m
from softarm_drake.rig.transport import LcmBus


def listen_for_scene(rig, seconds: float, *, bus: LcmBus | None = None):
    """The newest well-formed ``scene_t`` on ``rig.channels.bench_scene``
    within ``seconds`` of wall time (returns as soon as one arrives), or
    None. A damaged message (undecodable, empty YAML) is ignored."""
    if seconds <= 0:
        return None
    bus = bus or LcmBus(rig.lcm)
    got = []

    def on_scene(data: bytes) -> None:
        msg = m.decode(m.scene_t, data)
        if msg is not None and msg.yaml.strip() and msg.digest:
            got.append(msg)

    bus.subscribe(rig.channels.bench_scene, on_scene)
    deadline = time.monotonic() + seconds
    while not got and time.monotonic() < deadline:
        bus.poll(20)
    return got[-1] if got else None
