"""Opening Zenoh sessions that only ever talk to the endpoints we name.

Zenoh's default configuration scouts for peers by multicast on every interface and listens on a random port of
all addresses; on a shared machine that lets unrelated runs find each other. Every session here is a peer with
multicast scouting off, listening and connecting exactly where asked (DESIGN.md §1: explicit loopback endpoints).
"""

from __future__ import annotations

import ipaddress
import json
import re
import socket
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import zenoh

_ENDPOINT = re.compile(r"(?P<proto>tcp|tls)/(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(?P<port>[0-9]{1,5})")


def check_endpoint(endpoint: str, *, allow_port_zero: bool = False) -> str:
    """Return ``endpoint`` if it looks like ``tcp/HOST:PORT`` (or ``tls/HOST:PORT``); raise ValueError otherwise."""
    m = _ENDPOINT.fullmatch(endpoint) if isinstance(endpoint, str) else None
    if m is None:
        raise ValueError(f"invalid endpoint {endpoint!r}: expected tcp/HOST:PORT, e.g. tcp/127.0.0.1:7447 "
                         "(or tls/HOST:PORT with TLS settings)")
    port = int(m["port"])
    if not (0 if allow_port_zero else 1) <= port <= 65535:
        raise ValueError(f"invalid endpoint {endpoint!r}: port {port} out of range")
    return endpoint


def session_config(listen: Sequence[str] = (), connect: Sequence[str] = (),
                   tls: Mapping[str, Any] | None = None, auth: Mapping[str, Any] | None = None) -> zenoh.Config:
    """Peer-mode config: no multicast scouting, listening/connecting only on the given endpoints.

    ``tls``: Zenoh config entries for ``tls/`` endpoints (``transport/link/tls/...``, built by
    :func:`cosim.bus.remote.tls_entries` or read by ``load_tls_entries`` from a ``--tls-config`` file).
    ``auth``: Zenoh entries for authentication and access control (:mod:`cosim.bus.credentials`).
    """
    if isinstance(listen, str) or isinstance(connect, str):
        raise TypeError("listen and connect are sequences of endpoints, not one string")
    listen = [check_endpoint(e, allow_port_zero=True) for e in listen]
    connect = [check_endpoint(e) for e in connect]
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    # An explicit empty list matters: left unset, a peer listens on tcp/[::]:0 (every interface).
    config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("connect/endpoints", json.dumps(connect))
    if any(e.startswith("tls/") for e in [*listen, *connect]) and not tls:
        raise ValueError("tls/ endpoints need TLS settings (--tls-config FILE; see docs/remote.md)")
    for path, value in [*(tls or {}).items(), *(auth or {}).items()]:
        config.insert_json5(path, json.dumps(value))  # zenoh rejects unknown keys: a typo fails loudly here
    return config


def open_session(listen: Sequence[str] = (), connect: Sequence[str] = (),
                 tls: Mapping[str, Any] | None = None, auth: Mapping[str, Any] | None = None) -> zenoh.Session:
    """Open a peer session (see module doc). Connecting to an endpoint nobody listens on yet is not an error:
    Zenoh keeps retrying in the background, so a controller may start before the master."""
    return zenoh.open(session_config(listen, connect, tls, auth))


def declare_fast_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A publisher for per-tick messages: sent at once (``express``, no batching) and never silently dropped
    (``BLOCK``: a lockstep master waiting on a dropped command would stall a whole period)."""
    return session.declare_publisher(
        key, express=True, congestion_control=zenoh.CongestionControl.BLOCK, priority=zenoh.Priority.REAL_TIME
    )


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (bind to port 0 and ask the kernel which it gave)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(predicate: Callable[[], bool], timeout: float, interval: float = 0.005) -> bool:
    """Poll ``predicate`` until it is true (return True) or ``timeout`` seconds pass (return False)."""
    deadline = time.monotonic() + timeout
    while True:
        if predicate():
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(interval)


def exposure_error(endpoint: str) -> str | None:
    """Why listening on ``endpoint`` would expose the run, or None (loopback, or TLS-encrypted).

    Authentication keeps strangers out of the run, but plain TCP beyond loopback still shows every state and
    command to anyone on the network path, and lets them probe the listener; so it needs an explicit opt-in.
    """
    m = _ENDPOINT.fullmatch(check_endpoint(endpoint, allow_port_zero=True))
    assert m is not None
    host = m["host"].strip("[]")
    if m["proto"] == "tls" or host == "localhost":
        return None
    try:
        if ipaddress.ip_address(host).is_loopback:
            return None
    except ValueError:
        pass  # a host name: it may resolve to any interface
    return (f"{endpoint} listens beyond loopback without TLS: anyone on that network can read the run's traffic; "
            "use tls/ with --tls-config (docs/remote.md) or an SSH tunnel, or pass --insecure on a trusted network")
