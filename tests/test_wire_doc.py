"""docs/wire.md is the protocol: a controller written from that page alone (Zenoh config, credentials file, keys,
and a struct decoder/encoder of the layouts, importing nothing of cosim.bus) joins a real lockstep run, decodes
every state and the closing control message, and answers every state with commands the master must accept as
they were sent; one command of version 2 must be refused and logged in one line."""

from __future__ import annotations

import json
import math
import queue
import struct
import time
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import zenoh

from tests.master_helpers import events, run_in_thread, scenario

VERSION = 3
NAME_CHARS = set("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_.-")
WRONG_VERSION_TICK = 100


class Buf:
    """Little-endian reads from one payload (docs/wire.md, "Messages")."""

    def __init__(self, data: bytes) -> None:
        self.data, self.pos = data, 0

    def take(self, fmt: str) -> tuple[Any, ...]:
        values = struct.unpack_from("<" + fmt, self.data, self.pos)
        self.pos += struct.calcsize("<" + fmt)
        return values

    def name(self, may_be_empty: bool = False) -> str:
        (n,) = self.take("B")
        text = self.data[self.pos : self.pos + n].decode("ascii")
        self.pos += n
        assert (n == 0 and may_be_empty) or (1 <= n <= 64 and set(text) <= NAME_CHARS), text
        return text


def decode(data: bytes) -> dict[str, Any]:
    b = Buf(data)
    magic, version, kind = b.take("2sBB")
    assert magic == b"CS" and version == VERSION, (magic, version)
    msg: dict[str, Any] = {"kind": kind, "run": b.name()}
    msg["tick"], msg["t"], msg["seq"] = b.take("qdQ")
    if kind == 1:
        msg["pose"], msg["reference"] = b.take("13d"), b.take("10d")
        (msg["budget_s"],) = b.take("d")
        msg["active"] = b.name(may_be_empty=True)
        (n,) = b.take("B")
        msg["applied"] = b.take(f"{n}d")
    elif kind == 2:
        msg["controller"] = b.name()
        (n,) = b.take("B")
        msg["forces"] = b.take(f"{n}d")
        msg["solve_ms"], msg["status"], msg["sent_ns"] = b.take("dBQ")
    else:
        assert kind == 3, kind
        msg["action"] = b.name()
        (n,) = b.take("I")
        msg["payload"] = json.loads(data[b.pos : b.pos + n].decode("utf-8"))
        b.pos += n
    assert b.pos == len(data), "trailing bytes"
    return msg


def _name_bytes(text: str) -> bytes:
    return struct.pack("<B", len(text)) + text.encode("ascii")


def command(run: str, tick: int, t: float, seq: int, name: str, forces: list[float], solve_ms: float,
            version: int = VERSION) -> bytes:
    head = b"CS" + struct.pack("<BB", version, 2) + _name_bytes(run) + struct.pack("<qdQ", tick, t, seq)
    body = _name_bytes(name) + struct.pack(f"<B{len(forces)}d", len(forces), *forces)
    return head + body + struct.pack("<dBQ", solve_ms, 0, time.monotonic_ns())


def _session(endpoint: str, credentials: dict[str, str]) -> zenoh.Session:
    config = zenoh.Config()
    for path, value in {"mode": "peer", "scouting/multicast/enabled": False, "listen/endpoints": [],
                        "connect/endpoints": [endpoint], **credentials}.items():
        config.insert_json5(path, json.dumps(value))
    return zenoh.open(config)


def _wait_file(path: Path, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.02)


def _fly_probe(probe: Any, run: str, received: queue.Queue[tuple[str, bytes]], thread: Any) -> list[dict]:
    """Answer every state until the run ends; returns what was sent (tick, forces, solve_ms)."""
    sent, seq = [], 0
    pub = probe["session"].declare_publisher(f"cosim/{run}/cmd/probe")
    probe["entities"].append(pub)
    probe["entities"].append(probe["session"].liveliness().declare_token(f"cosim/{run}/alive/probe"))  # last
    while thread.is_alive():
        try:
            key, data = received.get(timeout=0.05)
        except queue.Empty:
            continue
        probe["log"].append((key, data))
        if not key.endswith("/state"):
            continue
        state = decode(data)
        forces = [3.9 + 0.001 * i + 1e-6 * state["tick"] for i in range(6)]
        solve = 0.125 + 1e-4 * state["tick"]
        version = 2 if state["tick"] == WRONG_VERSION_TICK else VERSION
        seq += 1
        pub.put(command(run, state["tick"], state["t"], seq, "probe", forces, solve, version))
        sent.append({"tick": state["tick"], "forces": forces, "solve_ms": solve})
    return sent


def test_a_controller_written_from_the_doc_flies_a_real_run(tmp_path: Path) -> None:
    sc = scenario([{"name": "pid", "module": "controllers.geometric", "active": True},
                   {"name": "probe", "module": "controllers.geometric", "attach": True}], duration=1.0,
                  timing={"mode": "lockstep"})
    _master, thread, result = run_in_thread(sc, tmp_path, run_id="wire")
    run_dir = tmp_path / "wire"
    _wait_file(run_dir / "private" / "probe.json")
    _wait_file(run_dir / "manifest.json")
    endpoint = json.loads((run_dir / "manifest.json").read_text())["endpoint"]
    probe: dict[str, Any] = {"session": _session(endpoint, json.loads((run_dir / "private" / "probe.json")
                                                                      .read_text())), "entities": [], "log": []}
    received: queue.Queue[tuple[str, bytes]] = queue.Queue()
    try:
        for key in ("state", "control"):  # callbacks only queue: no Zenoh call inside a Zenoh callback
            probe["entities"].append(probe["session"].declare_subscriber(
                f"cosim/wire/{key}", lambda s: received.put((str(s.key_expr), s.payload.to_bytes()))))
        sent = _fly_probe(probe, "wire", received, thread)
        thread.join(timeout=30)
        time.sleep(0.2)
        while not received.empty():
            probe["log"].append(received.get())
    finally:
        for entity in probe["entities"]:
            entity.undeclare()
        probe["session"].close()
    assert "error" not in result, result
    manifest = result["manifest"]
    assert manifest["status"] == "completed" and manifest["ticks"] == 250
    _check_states(run_dir, [decode(d) for k, d in probe["log"] if k.endswith("/state")])
    _check_commands(run_dir, sent)
    controls = [decode(d) for k, d in probe["log"] if k.endswith("/control")]
    assert [(c["kind"], c["action"], c["payload"]) for c in controls] == [(3, "stop", {})]
    assert manifest["bus"]["garbage"] == 1


def _check_states(run_dir: Path, states: list[dict[str, Any]]) -> None:
    ticks = pq.read_table(run_dir / "ticks.parquet").to_pandas()
    assert [s["tick"] for s in states] == list(range(250))
    assert all(s["kind"] == 1 and s["run"] == "wire" and s["budget_s"] == 0.004 for s in states)
    assert [s["seq"] for s in states] == sorted({s["seq"] for s in states})
    pose_cols = ["px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz"]
    np.testing.assert_array_equal([s["pose"] for s in states], ticks[pose_cols].to_numpy())
    np.testing.assert_array_equal([s["t"] for s in states], ticks["t"].to_numpy())
    ref = np.array([s["reference"] for s in states])
    np.testing.assert_array_equal(ref[:, [0, 1, 2, 9]], ticks[["ref_px", "ref_py", "ref_pz", "ref_yaw"]].to_numpy())
    np.testing.assert_array_equal(ref[:, 3:6], ticks[["ref_vx", "ref_vy", "ref_vz"]].to_numpy())
    assert [s["active"] for s in states] == list(ticks["active"])
    applied = np.array([s["applied"] for s in states[1:]])
    np.testing.assert_array_equal(applied, ticks[[f"f{i}" for i in range(1, 7)]].to_numpy()[:-1])


def _check_commands(run_dir: Path, sent: list[dict[str, Any]]) -> None:
    ticks = pq.read_table(run_dir / "ticks.parquet").to_pandas()
    assert [s["tick"] for s in sent] == list(range(250))
    for s in sent:
        row = ticks.iloc[s["tick"]]
        if s["tick"] == WRONG_VERSION_TICK:  # refused whole: nothing of it recorded
            assert not row["probe__received"] and math.isnan(row["probe__f1"])
            continue
        assert [row[f"probe__f{i}"] for i in range(1, 7)] == s["forces"]
        assert row["probe__solve_ms"] == s["solve_ms"] and row["probe__received"]
    refused = [e for e in events(run_dir) if e["event"] == "invalid_command"]
    assert len(refused) == 1 and refused[0]["controller"] == "probe" and refused[0]["tick"] == WRONG_VERSION_TICK
    assert refused[0]["reason"] == f"unsupported version 2 (this end speaks {VERSION}; docs/wire.md)"
