"""`cosim run --mcap` / `cosim export RUN --mcap`: one MCAP per run, read back with the `mcap` package's reader and
every message decoded independently of the writer (protobuf from the file's own FileDescriptorSets with
google.protobuf; JSON checked against the channel's JSON schema), compared with ticks.parquet, events.jsonl and
manifest.json."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from typer.testing import CliRunner

from cosim.cli import app
from tests.master_helpers import REPO

TOPICS = {"/tf/body", "/tf/reference", "/scene", "/scene/rotor_forces", "/events", "/events/overrun_bursts",
          "/error_mm", "/attitude_deg", "/rotor_forces", "/timing", "/ticks"}
POSE_RATE_HZ, PERIOD = 50.0, 0.004


def short_scenario(tmp: Path, duration: float = 2.0) -> Path:
    """scenarios/pid_shadow.toml, shortened: force offsets at 0.5 s, the swap at 1.0 s."""
    text = (REPO / "scenarios" / "pid_shadow.toml").read_text()
    text = text.replace('"vehicles/', f'"{REPO}/scenarios/vehicles/').replace(
        '"environments/', f'"{REPO}/scenarios/environments/')
    text = text.replace("duration = 12.0", f"duration = {duration}").replace("at = 4.0 ", "at = 0.5 ").replace(
        "at = 8.0 ", "at = 1.0 ")
    path = tmp / "short.toml"
    path.write_text(text)
    return path


def decoder(schema_name: str, encoding: str, data: bytes) -> Any:
    """A function bytes -> decoded message for one schema (protobuf FileDescriptorSet, or a JSON schema)."""
    if encoding == "protobuf":
        fds = descriptor_pb2.FileDescriptorSet.FromString(data)
        pool = descriptor_pool.DescriptorPool()
        todo = list(fds.file)
        while todo:  # dependencies first, whatever order the set lists them in
            f = todo.pop(0)
            if all(_has(pool, d) for d in f.dependency):
                pool.Add(f)
            else:
                todo.append(f)
        cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))
        return cls.FromString
    assert encoding == "jsonschema", encoding
    schema = json.loads(data)

    def decode(raw: bytes) -> Any:
        msg = json.loads(raw)
        check_json(msg, schema)
        return msg

    return decode


def _has(pool: descriptor_pool.DescriptorPool, name: str) -> bool:
    try:
        pool.FindFileByName(name)
        return True
    except KeyError:
        return False


def check_json(value: Any, schema: dict[str, Any]) -> None:
    """The subset of JSON Schema the channels use: object / number / integer / string, known keys only."""
    kind = schema.get("type")
    if kind == "object":
        assert isinstance(value, dict), value
        props = schema.get("properties", {})
        for key, item in value.items():
            assert key in props, (key, sorted(props))
            check_json(item, props[key])
    elif kind == "number":
        assert isinstance(value, (int, float)) and math.isfinite(value), value
    elif kind == "integer":
        assert isinstance(value, int), value
    elif kind == "string":
        assert isinstance(value, str), value


def read_mcap(path: Path) -> tuple[Any, dict[str, list[tuple[int, Any]]], dict[str, dict[str, str]], dict]:
    """Summary, decoded messages per topic (log time, message), metadata by name, attachments by name."""
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        decoders = {c.id: decoder(summary.schemas[c.schema_id].name, summary.schemas[c.schema_id].encoding,
                                  summary.schemas[c.schema_id].data) for c in summary.channels.values()}
        messages: dict[str, list[tuple[int, Any]]] = {c.topic: [] for c in summary.channels.values()}
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            messages[channel.topic].append((message.log_time, decoders[channel.id](message.data)))
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = {a.name: a.data for a in reader.iter_attachments()}
    return summary, messages, metadata, attachments


def bursts(events: list[dict[str, Any]], gap: float = 0.1) -> int:
    """Overrun events grouped by gaps over ``gap`` s (what /events/overrun_bursts summarises)."""
    times = [e["t"] for e in events if e["event"] == "overrun"]
    return sum(1 for i, t in enumerate(times) if i == 0 or t > times[i - 1] + gap)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("mcap")
    result = CliRunner().invoke(app, ["run", str(short_scenario(tmp)), "--fleet", "inprocess", "--mcap", "--out",
                                      str(tmp / "runs"), "--run-id", "rec"])
    assert result.exit_code == 0, result.output
    assert "mcap: " in result.output
    return tmp / "runs" / "rec"


def test_every_channel_decodes_and_matches_the_run_log(recorded: Path) -> None:
    summary, messages, metadata, attachments = read_mcap(recorded / "run.mcap")
    # the SDK writes a channel with its first message: a run without overruns has no burst channel
    assert set(messages) - {"/events/overrun_bursts"} == TOPICS - {"/events/overrun_bursts"}
    table = pq.read_table(recorded / "ticks.parquet")
    rows = table.num_rows
    assert rows == 500
    events = [json.loads(line) for line in (recorded / "events.jsonl").read_text().splitlines()]
    assert len(messages.get("/events/overrun_bursts", [])) == bursts(events)
    assert all(messages[t] for t in TOPICS - {"/events/overrun_bursts"})
    # Poses at 50 Hz: every 5th tick, the plant's true pose of that tick.
    step = round(1 / (POSE_RATE_HZ * PERIOD))
    poses = messages["/tf/body"]
    assert len(poses) == len(messages["/tf/reference"]) == math.ceil(rows / step)
    true_px = table.column("true_px").to_numpy()
    np.testing.assert_array_equal([m.translation.x for _, m in poses], true_px[::step])
    assert {(m.parent_frame_id, m.child_frame_id) for _, m in poses} == {("world", "body")}
    # Every tick, every column, typed, with its unit.
    ticks = [m for _, m in messages["/ticks"]]
    assert len(ticks) == rows
    fields = {f.name: f for f in ticks[0].DESCRIPTOR.fields}
    assert list(fields) == table.column_names
    for name in ("px", "true_qw", "f3", "pid__solve_ms", "tick", "overrun", "active", "pid_stiff__received"):
        want = table.column(name).to_pylist()
        got = [getattr(m, name) for m in ticks]
        assert got == want or np.allclose(got, want, equal_nan=True), name
    units = json.loads(summary.channels[_channel(summary, "/ticks")].metadata["units"])
    assert units == {f.name: f.metadata[b"unit"].decode() for f in table.schema}
    assert units["px"] == "m" and units["pid__solve_ms"] == "ms" and units["f1"] == "N"
    # Events: every line of events.jsonl, in order, as a Log named by its kind.
    assert [m.name for _, m in messages["/events"]] == [e["event"] for e in events]
    swap = next(m for _, m in messages["/events"] if m.name == "swap")
    assert json.loads(swap.message)["to"] == "pid_stiff"
    # The manifest as metadata (every key, its value as JSON) and attachments.
    manifest = json.loads((recorded / "manifest.json").read_text())
    assert {k: json.loads(v) for k, v in metadata["manifest"].items()} == manifest
    assert attachments["manifest.json"] == (recorded / "manifest.json").read_bytes()
    assert json.loads(attachments["scenario.json"]) == manifest["scenario"]
    assert metadata["columns"]["px"].startswith("m | ")
    # Chunked and compressed.
    assert summary.chunk_indexes and {c.compression for c in summary.chunk_indexes} == {"zstd"}


def _channel(summary: Any, topic: str) -> int:
    return next(c.id for c in summary.channels.values() if c.topic == topic)


def test_scene_has_the_room_the_vehicle_and_force_arrows_in_newtons(recorded: Path) -> None:
    _summary, messages, _metadata, _attachments = read_mcap(recorded / "run.mcap")
    static = messages["/scene"][0][1]
    by_id = {e.id: e for e in static.entities}
    assert by_id["room"].frame_id == "world" and len(by_id["room"].cubes) == 2  # wall.toml: floor and one wall
    assert by_id["vehicle"].frame_id == "body" and len(by_id["vehicle"].cylinders) == 6
    table = pq.read_table(recorded / "ticks.parquet", columns=["f1", "f2", "f3", "f4", "f5", "f6"])
    arrows = messages["/scene/rotor_forces"][40][1].entities[0].arrows
    forces = [table.column(f"f{i}")[200].as_py() for i in range(1, 7)]  # the 41st arrow set: tick 200
    assert [a.shaft_length for a in arrows] == pytest.approx([0.05 * f for f in forces])


def test_export_of_the_run_gives_the_same_file(recorded: Path, tmp_path: Path) -> None:
    out = tmp_path / "again.mcap"
    result = CliRunner().invoke(app, ["export", str(recorded), "--mcap", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.read_bytes() == (recorded / "run.mcap").read_bytes()


@pytest.mark.parametrize("what", ["empty", "no-manifest-ticks", "missing", "file"])
def test_export_of_what_is_not_a_run_is_one_line_exit_2(tmp_path: Path, what: str) -> None:
    target = tmp_path / what
    if what == "empty":
        target.mkdir()
    elif what == "no-manifest-ticks":
        target.mkdir()
        (target / "manifest.json").write_text('{"run_id": "x"}')
    elif what == "file":
        target.write_text("x")
    result = CliRunner().invoke(app, ["export", str(target), "--mcap"])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and str(target) in lines[0]
