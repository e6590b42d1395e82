"""The live view: a real lockstep run served over the Foxglove WebSocket protocol, watched by a client written from
the ws-protocol spec (benchmarks/viewing_client.py); every message decoded with the schema its channel advertised.
Bad addresses and a busy port: one line, exit 2, nothing run."""

from __future__ import annotations

import base64
import json
import math
import socket
from pathlib import Path

import pytest
from typer.testing import CliRunner

from benchmarks.viewing_client import ViewerClient
from cosim.bus.session import free_port
from cosim.cli import app
from cosim.master.loop import Master, RunOptions
from cosim.scenario.loading import load_scenario
from cosim.viewing.live import LiveServer
from tests.test_viewing_mcap import PERIOD, POSE_RATE_HZ, TOPICS, bursts, decoder, short_scenario


def test_a_client_receives_every_channel_of_a_running_lockstep_run(tmp_path: Path) -> None:
    port = free_port()
    live = LiveServer("127.0.0.1", port, wait_s=20.0)  # the publisher holds its first message for the client
    client = ViewerClient("127.0.0.1", port)
    client.start()
    try:
        sc = load_scenario(short_scenario(tmp_path))
        master = Master(sc, RunOptions(runs_dir=tmp_path / "runs", run_id="live", fleet="inprocess",
                                       observers=(live.observer,)))
        manifest = master.run()
    finally:
        live.close()
    got = client.close()
    assert manifest["status"] == "completed" and manifest["ticks"] == 500
    assert {ch["topic"] for ch in got.channels.values()} == TOPICS
    decoded: dict[str, list] = {}
    for ch in got.channels.values():
        schema = base64.b64decode(ch["schema"]) if ch["schemaEncoding"] == "protobuf" else ch["schema"].encode()
        decode = decoder(ch["schemaName"], ch["schemaEncoding"], schema)
        decoded[ch["topic"]] = [decode(payload) for _, payload in got.messages.get(ch["topic"], [])]
    events = [json.loads(line) for line in (master.run_dir / "events.jsonl").read_text().splitlines()]
    assert all(decoded[t] for t in TOPICS - {"/events/overrun_bursts"}), {t: len(v) for t, v in decoded.items()}
    assert len(decoded["/events/overrun_bursts"]) == bursts(events)
    # Poses at the stated rate; every tick on /ticks; every event of events.jsonl, in order.
    assert len(decoded["/tf/body"]) == math.ceil(500 / round(1 / (POSE_RATE_HZ * PERIOD)))
    assert [m.tick for m in decoded["/ticks"]] == list(range(500))
    assert [m.name for m in decoded["/events"]] == [e["event"] for e in events]
    assert {m["active"] for m in decoded["/timing"]} == {"pid", "pid_stiff"}
    assert all(m["deadline_ms"] == 4.0 for m in decoded["/timing"])


def _one_line_exit_2(args: list[str], out: Path) -> str:
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "Traceback" not in result.output, result.output
    assert not out.exists() or not any(out.iterdir())  # nothing ran
    return lines[0]


@pytest.mark.parametrize("address", ["0.0.0.0:8765", "192.168.1.2:8765", "example.com:1", "127.0.0.1", ":80",
                                     "127.0.0.1:99999", "[::]:8765"])
def test_an_address_beyond_loopback_or_malformed_is_refused(tmp_path: Path, address: str) -> None:
    line = _one_line_exit_2(["run", str(short_scenario(tmp_path)), "--fleet", "inprocess", "--foxglove-at", address,
                             "--out", str(tmp_path / "runs")], tmp_path / "runs")
    assert "--foxglove-at" in line


def test_a_busy_port_is_one_line_and_nothing_runs(tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        line = _one_line_exit_2(["run", str(short_scenario(tmp_path)), "--fleet", "inprocess", "--foxglove-at",
                                 f"127.0.0.1:{port}", "--out", str(tmp_path / "runs")], tmp_path / "runs")
    assert str(port) in line and "in use" in line
