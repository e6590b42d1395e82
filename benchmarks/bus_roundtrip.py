"""µs of bus overhead per control tick: state -> command round trip to a real controller process over Zenoh
(loopback TCP, peer mode), minus the solve time the controller reports, so it is the cost the bus adds.

Two buses run side by side, tick for tick: a plain one and one with the run's security (Zenoh usrpwd
authentication on the master's listener + its access-control list, cosim/bus/credentials.py). Alternating
single ticks between them puts this machine's load on both alike, so their ratio is the price of security.

The controller is the baseline geometric one (`python -m controllers.geometric`), driven lockstep as the master
does: publish a state, wait for its command, repeat. Both sides use the production code paths (cosim.bus
sessions and messages; the shared controller runtime; a callback that only queues, on this side too).
"""

from __future__ import annotations

import os
import queue
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import zenoh

from benchmarks.common import stats_us, write_result
from cosim.bus import keys
from cosim.bus.credentials import RunCredentials, credential_pipe, make_private_dir
from cosim.bus.messages import CommandMsg, StateMsg, decode, encode
from cosim.bus.session import declare_fast_publisher, free_port, open_session, wait_for

REPO = Path(__file__).resolve().parents[1]
RUN = "bench"
PERIOD = 0.004
_POSE = np.array([0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
_REFERENCE = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])


class Bus:
    """A master-side session and one controller process; ``secured``: with the run's auth + ACL."""

    def __init__(self, secured: bool) -> None:
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        creds = RunCredentials(RUN, ["pid"]) if secured else None
        self._private = tempfile.TemporaryDirectory()
        auth = creds.master_entries(make_private_dir(Path(self._private.name))) if creds is not None else None
        self.session = open_session(listen=[endpoint], auth=auth)
        self.replies: queue.SimpleQueue[tuple[int, bytes]] = queue.SimpleQueue()
        alive: list[str] = []

        def on_alive(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                alive.append(str(sample.key_expr))

        self._entities = [
            self.session.declare_subscriber(keys.cmd_wildcard(RUN), self._on_cmd),
            self.session.liveliness().declare_subscriber(keys.alive_wildcard(RUN), on_alive, history=True)]
        self.pub = declare_fast_publisher(self.session, keys.state_key(RUN))
        self.token = self.session.liveliness().declare_token(keys.alive_key(RUN, keys.MASTER))
        fds = (credential_pipe(creds.controller_entries("pid")),) if creds is not None else ()
        extra = ["--credentials-fd", str(fds[0])] if fds else []
        self.proc = subprocess.Popen([sys.executable, "-m", "controllers.geometric", "--connect", endpoint, "--run",
                                      RUN, "--name", "pid", *extra], cwd=REPO, stderr=subprocess.PIPE, pass_fds=fds)
        for fd in fds:
            os.close(fd)
        self.pose = _POSE.copy()
        if not wait_for(lambda: keys.alive_key(RUN, "pid") in alive, 30.0):
            self.close()
            raise RuntimeError("controller did not come up within 30 s")

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        self.replies.put((time.perf_counter_ns(), sample.payload.to_bytes()))

    def tick(self, k: int) -> tuple[int, int]:
        """One state -> command round trip: (round trip ns, the controller's solve time ns)."""
        self.pose[0] = 1e-4 * np.sin(k)  # not a constant input: the law really runs
        t0 = time.perf_counter_ns()
        self.pub.put(encode(StateMsg(RUN, k, k * PERIOD, k, self.pose, _REFERENCE, PERIOD, "pid")))
        t1, data = self.replies.get(timeout=5.0)
        msg = decode(data)
        if not isinstance(msg, CommandMsg) or msg.tick != k:
            raise RuntimeError(f"unexpected reply {msg!r} for tick {k}")
        return t1 - t0, int(msg.solve_ms * 1e6)

    def close(self) -> None:
        self.token.undeclare()  # the controller exits when the master's token goes
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=5)
        for entity in (*self._entities, self.pub):
            entity.undeclare()
        self.session.close()
        self._private.cleanup()


def measure(ticks: int, warmup: int = 200) -> dict[bool, tuple[np.ndarray, np.ndarray]]:
    """Per variant (secured False / True): round trips (ns) and solve times (ns), ticks interleaved."""
    buses = {secured: Bus(secured) for secured in (False, True)}
    out = {s: (np.empty(ticks, dtype=np.int64), np.empty(ticks, dtype=np.int64)) for s in buses}
    try:
        for k in range(-warmup, ticks):
            order = (False, True) if k % 2 == 0 else (True, False)
            for secured in order:
                rtt, solve = buses[secured].tick(k + warmup)
                if k >= 0:
                    out[secured][0][k], out[secured][1][k] = rtt, solve
    finally:
        for bus in buses.values():
            bus.close()
    return out


def main(ticks: int = 5000) -> dict:
    data = measure(ticks)
    (rtt, solve), (rtt_s, solve_s) = data[False], data[True]
    overhead, plain_rtt, secure_rtt = stats_us(rtt - solve), stats_us(rtt), stats_us(rtt_s)
    cost = (secure_rtt["p50_us"] - plain_rtt["p50_us"]) / plain_rtt["p50_us"]
    result = {
        "description": __doc__.strip().splitlines()[0],
        "ticks": ticks, "transport": "zenoh peer, tcp/127.0.0.1, express publishers",
        "controller": "controllers.geometric (separate process)",
        "overhead": overhead, "round_trip": plain_rtt, "solve": stats_us(solve),
        "secured": {"what": "usrpwd authentication + access_control (default deny, per-controller rules)",
                    "overhead": stats_us(rtt_s - solve_s), "round_trip": secure_rtt, "solve": stats_us(solve_s),
                    "round_trip_p50_ratio": secure_rtt["p50_us"] / plain_rtt["p50_us"],
                    "security_cost_of_round_trip_p50": cost,
                    "paired_difference_p50_us": float(np.median(rtt_s - rtt)) / 1e3},
    }
    path = write_result("bus_roundtrip", result)
    print(f"bus_roundtrip: overhead (round trip - solve) p50 {overhead['p50_us']:.0f} µs p90 "
          f"{overhead['p90_us']:.0f} µs p99 {overhead['p99_us']:.0f} µs over {ticks} ticks; solve p50 "
          f"{result['solve']['p50_us']:.0f} µs; round trip p50 secured {secure_rtt['p50_us']:.0f} µs vs plain "
          f"{plain_rtt['p50_us']:.0f} µs ({100 * cost:+.1f} %) -> {path}")
    return result


if __name__ == "__main__":
    main()
