"""What the master can see of who is on its bus: every Zenoh session that opened or closed a transport to it.

Zenoh refuses an unauthenticated peer during the handshake and drops ACL-denied messages in its routing layer;
neither reaches Python (Zenoh's own log says so on the refused side). What does reach the master is the
transport of every *authenticated* session, so the run's event log lists each one (its Zenoh id, kind and
link), and a session beyond the run's own participants stands out there.
"""

from __future__ import annotations

import queue
import time
from collections.abc import Callable
from typing import Any

import zenoh


class PeerWatch:
    """Queue transport events from Zenoh's callback thread (which must not call Zenoh) for the master's loop."""

    def __init__(self, session: zenoh.Session) -> None:
        self._events: queue.SimpleQueue[tuple[str, str, str, float]] = queue.SimpleQueue()
        self.opened = 0
        self._listener = session.info.declare_transport_events_listener(self._on_event, history=True)

    def _on_event(self, event: Any) -> None:
        transport = event.transport
        kind = "peer_connected" if "PUT" in str(event.kind) else "peer_disconnected"
        self._events.put((kind, str(transport.zid), str(transport.whatami), time.time()))

    def drain(self, write: Callable[..., object], tick: int) -> None:
        """Write every queued event with ``write(kind, tick=..., zid=..., whatami=..., wall_time=...)``."""
        while not self._events.empty():
            kind, zid, whatami, wall = self._events.get_nowait()
            self.opened += kind == "peer_connected"
            write(kind, tick=tick, zid=zid, whatami=whatami, wall_time=wall)

    def undeclare(self) -> None:
        self._listener.undeclare()
