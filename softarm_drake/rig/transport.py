"""LCM for the rig's own message handling, without losing messages.

Why not ``pydrake.lcm.DrakeLcm`` for receiving: a DrakeLcm subscription
queues one message per channel, and pydrake gives no way to deepen the queue
(``Subscribe`` returns nothing to configure). A burst on one channel between
two ``HandleSubscriptions`` calls (the serial bridge's 100 Hz telemetry, a
vented emulator running on to the end of its trial, resent commands) then
loses all but one message. :class:`LcmBus` uses LCM's own Python binding
with a deep queue on every subscription instead. Drake's ``LcmPublisherSystem``
still publishes the station's scheduled messages on a DrakeLcm; both talk on
the same URL, so the two meet on the wire.

The channel suffix of Drake's ``DrakeLcmParams`` is honoured the way DrakeLcm
does: appended to every channel published and subscribed.
"""

from __future__ import annotations

import select

import lcm

#: messages a subscription may hold between two polls
QUEUE_CAPACITY = 100_000


class LcmBus:
    """One LCM instance: ``publish``, ``subscribe``, ``subscribe_all``, ``poll``.

    Args:
        params: Drake's ``DrakeLcmParams`` (``lcm_url``, ``channel_suffix``), or a URL.
    """

    def __init__(self, params):
        url = params if isinstance(params, str) else params.lcm_url
        self.url = url
        self.suffix = "" if isinstance(params, str) else params.channel_suffix
        try:
            self._lcm = lcm.LCM(url)
        except (OSError, RuntimeError, ValueError) as exc:
            raise RuntimeError(f"cannot open LCM on {url!r}: {exc}") from exc
        self._subscriptions = []

    def channel(self, name: str) -> str:
        """The channel's name on the wire (with the suffix)."""
        return name + self.suffix

    def publish(self, channel: str, data: bytes) -> None:
        self._lcm.publish(self.channel(channel), data)

    def subscribe(self, channel: str, handler) -> None:
        """``handler(data: bytes)`` for every message on ``channel``."""
        sub = self._lcm.subscribe(self.channel(channel), lambda _channel, data: handler(data))
        sub.set_queue_capacity(QUEUE_CAPACITY)
        self._subscriptions.append(sub)

    def subscribe_all(self, handler) -> None:
        """``handler(channel: str, data: bytes)`` for every message on the bus."""
        sub = self._lcm.subscribe(".*", handler)
        sub.set_queue_capacity(QUEUE_CAPACITY)
        self._subscriptions.append(sub)

    def poll(self, timeout_ms: int = 0) -> int:
        """Handle every pending message, waiting up to ``timeout_ms`` for the
        first; returns how many were handled."""
        handled = 0
        wait = max(timeout_ms, 0) / 1000.0
        while True:
            ready, _, _ = select.select([self._lcm.fileno()], [], [], wait)
            if not ready:
                return handled
            self._lcm.handle()
            handled += 1
            wait = 0.0

    def drain(self, *, quiet_ms: int = 100, limit_s: float = 1.0) -> int:
        """Poll until the bus has been quiet for ``quiet_ms`` (at most
        ``limit_s``): what this process just sent comes back on multicast
        and reaches its run log before the log closes."""
        import time

        handled = 0
        deadline = time.monotonic() + limit_s
        while time.monotonic() < deadline:
            got = self.poll(quiet_ms)
            handled += got
            if not got:
                break
        return handled
