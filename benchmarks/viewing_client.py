"""A minimal Foxglove WebSocket client, written from the published ws-protocol spec (foxglove.websocket.v1) with
``websocket-client``: it subscribes to every advertised channel and keeps what arrives. Independent of cosim (and
of the Foxglove SDK), so the tests and benchmarks see the live view as a viewer does.

Spec (github.com/foxglove/ws-protocol, docs/spec.md): text frames are JSON with an ``op``; the server sends
``serverInfo`` and ``advertise`` (channels: id, topic, encoding, schemaName, schema, schemaEncoding; a protobuf
schema is a base64 FileDescriptorSet), the client answers ``subscribe`` (subscriptions: id, channelId). Binary
frames: opcode u8 (1 = message data) | subscription id u32 | log time u64 ns | payload, little endian.
"""

from __future__ import annotations

import json
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import websocket

#: The current name first (the SDK servers accept it), the ws-protocol spec's original name after.
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
_DATA = struct.Struct("<BIQ")


@dataclass
class Received:
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)  # channel id -> its advertisement
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)  # topic -> (log time ns, payload)
    server_info: dict[str, Any] = field(default_factory=dict)


class ViewerClient(threading.Thread):
    """Connects to ``ws://HOST:PORT``, subscribes to every channel as it is advertised, records the messages."""

    def __init__(self, host: str, port: int, connect_timeout: float = 10.0) -> None:
        super().__init__(name="viewer-client", daemon=True)
        self.url = f"ws://{host}:{port}"
        self.got = Received()
        self._subs: dict[int, str] = {}
        self._pending: list[dict[str, int]] = []
        self._closing = threading.Event()
        deadline = time.monotonic() + connect_timeout
        while True:
            try:
                self.ws = websocket.create_connection(self.url, subprotocols=SUBPROTOCOLS, timeout=0.02)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)

    def run(self) -> None:
        while not self._closing.is_set():
            try:
                opcode, data = self.ws.recv_data()
            except websocket.WebSocketTimeoutException:
                self._subscribe()
                continue
            except (websocket.WebSocketConnectionClosedException, OSError):
                return
            if opcode == websocket.ABNF.OPCODE_TEXT:
                self._text(json.loads(data))
            elif opcode == websocket.ABNF.OPCODE_BINARY and data and data[0] == 1:
                _, sub, log_time = _DATA.unpack_from(data)
                topic = self._subs.get(sub)
                if topic is not None:
                    self.got.messages.setdefault(topic, []).append((log_time, bytes(data[_DATA.size:])))

    def _text(self, msg: dict[str, Any]) -> None:
        if msg.get("op") == "serverInfo":
            self.got.server_info = msg
        elif msg.get("op") == "advertise":
            for ch in msg["channels"]:
                self.got.channels[ch["id"]] = ch
                sub = len(self._subs) + 1
                self._subs[sub] = ch["topic"]
                self._pending.append({"id": sub, "channelId": ch["id"]})

    def _subscribe(self) -> None:
        """Subscribe once the advertisements have paused for a moment: a subscription sent back at once to the
        first of a burst of advertisements was refused as an unknown channel by the SDK's server."""
        if self._pending:
            pending, self._pending = self._pending, []
            self.ws.send(json.dumps({"op": "subscribe", "subscriptions": pending}))

    def close(self) -> Received:
        self._closing.set()
        self.join(timeout=5.0)
        self.ws.close()
        return self.got


def main() -> None:
    """``python -m benchmarks.viewing_client --port P --out FILE``: watch until the server goes, then write the
    message count per topic (what the live benchmark's client process reports)."""
    import argparse
    from pathlib import Path

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--connect-timeout", type=float, default=60.0)
    args = parser.parse_args()
    client = ViewerClient(args.host, args.port, args.connect_timeout)
    client.start()
    client.join()  # returns when the server closes the connection
    got = client.close()
    args.out.write_text(json.dumps({topic: len(m) for topic, m in got.messages.items()}))


if __name__ == "__main__":
    main()
