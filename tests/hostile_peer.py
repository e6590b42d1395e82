"""A hostile Zenoh peer for the security tests: joins a run's endpoint and tries to steer it.

``python -m tests.hostile_peer ENDPOINT RUN CONTROLLER OTHER [--credentials FILE] [--seconds S]``: for S seconds
it (a) publishes zero-force commands on CONTROLLER's key for every tick it might be at, (b) sends stop and
swap-to-OTHER requests, (c) holds a liveliness token with CONTROLLER's name. It prints one JSON line: what it
sent and how many Zenoh peers it ever saw (0: the master refused the session).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from cosim.bus import keys
from cosim.bus.credentials import load_credentials
from cosim.bus.messages import CommandMsg, ControlMsg, encode
from cosim.bus.session import open_session


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("endpoint")
    p.add_argument("run")
    p.add_argument("controller")
    p.add_argument("other")
    p.add_argument("--credentials", type=Path, default=None)
    p.add_argument("--seconds", type=float, default=4.0)
    opts = p.parse_args()
    auth = load_credentials(opts.credentials) if opts.credentials else None
    session = open_session(connect=[opts.endpoint], auth=auth)
    run, name = opts.run, opts.controller
    token = session.liveliness().declare_token(keys.alive_key(run, name))
    cmd = session.declare_publisher(keys.cmd_key(run, name))
    control = session.declare_publisher(keys.control_key(run))
    zero = np.zeros(6)
    sent = {"commands": 0, "controls": 0}
    peers_seen = 0
    end = time.monotonic() + opts.seconds
    tick = 0
    while time.monotonic() < end:
        peers_seen = max(peers_seen, len(list(session.info.peers_zid())))
        for k in range(tick, tick + 50):  # whatever tick the master is at, some command matches it
            cmd.put(encode(CommandMsg(run, k, k * 0.004, k, name, zero, 0.1)))
        sent["commands"] += 50
        tick = (tick + 50) % 5000
        for action, payload in (("stop_run", {}), ("swap", {"controller": opts.other})):
            control.put(encode(ControlMsg(run, 0, 0.0, 1, action, payload)))
            sent["controls"] += 1
        time.sleep(0.002)
    token.undeclare()
    session.close()
    print(json.dumps({"sent": sent, "peers_seen": peers_seen}))


if __name__ == "__main__":
    main()
