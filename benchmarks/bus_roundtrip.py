"""µs of bus overhead per control tick: state -> command round trip to a real controller process over Zenoh
(loopback TCP, peer mode), minus the solve time the controller reports, so it is the cost the bus adds.

The controller is the baseline geometric one (`python -m controllers.geometric`), driven lockstep as the master
does: publish a state, wait for its command, repeat. Both sides use the production code paths (cosim.bus
sessions and messages; the shared controller runtime; a callback that only queues, on this side too).
"""

from __future__ import annotations

import queue
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import zenoh

from benchmarks.common import stats_us, write_result
from cosim.bus import keys
from cosim.bus.messages import CommandMsg, StateMsg, decode, encode
from cosim.bus.session import declare_fast_publisher, free_port, open_session, wait_for

REPO = Path(__file__).resolve().parents[1]
RUN = "bench"
PERIOD = 0.004


def measure(ticks: int, warmup: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """Per tick: round trip (ns) and the controller's reported solve time (ns)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = open_session(listen=[endpoint])
    replies: queue.SimpleQueue[tuple[int, bytes]] = queue.SimpleQueue()
    alive: list[str] = []

    def on_cmd(sample: zenoh.Sample) -> None:
        replies.put((time.perf_counter_ns(), sample.payload.to_bytes()))

    def on_alive(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            alive.append(str(sample.key_expr))

    sub = session.declare_subscriber(keys.cmd_wildcard(RUN), on_cmd)
    live = session.liveliness().declare_subscriber(keys.alive_wildcard(RUN), on_alive, history=True)
    pub = declare_fast_publisher(session, keys.state_key(RUN))
    token = session.liveliness().declare_token(keys.alive_key(RUN, keys.MASTER))
    proc = subprocess.Popen([sys.executable, "-m", "controllers.geometric", "--connect", endpoint, "--run", RUN,
                             "--name", "pid"], cwd=REPO, stderr=subprocess.PIPE)
    pose = np.array([0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    reference = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    rtt = np.empty(ticks, dtype=np.int64)
    solve = np.empty(ticks, dtype=np.int64)
    try:
        if not wait_for(lambda: keys.alive_key(RUN, "pid") in alive, 30.0):
            raise RuntimeError("controller did not come up within 30 s")
        for k in range(-warmup, ticks):
            pose[0] = 1e-4 * np.sin(k)  # not a constant input: the law really runs
            t0 = time.perf_counter_ns()
            pub.put(encode(StateMsg(RUN, k + warmup, (k + warmup) * PERIOD, k + warmup, pose, reference, PERIOD,
                                    "pid")))
            t1, data = replies.get(timeout=5.0)
            msg = decode(data)
            if not isinstance(msg, CommandMsg) or msg.tick != k + warmup:
                raise RuntimeError(f"unexpected reply {msg!r} for tick {k + warmup}")
            if k >= 0:
                rtt[k] = t1 - t0
                solve[k] = int(msg.solve_ms * 1e6)
    finally:
        token.undeclare()  # the controller exits when the master's token goes
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
        for entity in (live, sub, pub):
            entity.undeclare()
        session.close()
    return rtt, solve


def main(ticks: int = 5000) -> dict:
    rtt, solve = measure(ticks)
    overhead = stats_us(rtt - solve)
    result = {
        "description": __doc__.strip().splitlines()[0],
        "ticks": ticks, "transport": "zenoh peer, tcp/127.0.0.1, express publishers",
        "controller": "controllers.geometric (separate process)",
        "overhead": overhead, "round_trip": stats_us(rtt), "solve": stats_us(solve),
    }
    path = write_result("bus_roundtrip", result)
    print(f"bus_roundtrip: overhead (round trip - solve) p50 {overhead['p50_us']:.0f} µs p90 "
          f"{overhead['p90_us']:.0f} µs p99 {overhead['p99_us']:.0f} µs max {overhead['max_us']:.0f} µs over "
          f"{ticks} ticks; solve p50 {result['solve']['p50_us']:.0f} µs -> {path}")
    return result


if __name__ == "__main__":
    main()
