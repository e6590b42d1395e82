"""Self-describing run logs: units and descriptions on every tick column, strict-JSON events and
manifest, a schema version, ``cosim.log.read_run``; and the streaming conversion of the raw parts."""

from __future__ import annotations

import errno
import json
import math
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from cosim.log import SCHEMA_VERSION, UndescribedColumnError, column, read_run
from cosim.log import parts as raw
from cosim.log.strict_json import loads
from cosim.master.recorder import EventLog, RecordingError, TickRecorder, load_ticks
from tests.master_helpers import run, scenario

TWO = [
    {"name": "pid", "module": "controllers.geometric", "active": True},
    {"name": "faulty", "module": "controllers.faulty", "params": {"raise_ticks": [40]}},
]


@pytest.fixture(scope="module")
def two_controller_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    """A realtime run whose active controller raises on one tick: a missing command, so a NaN solve time."""
    faulty_active = [dict(TWO[0], active=False), dict(TWO[1], active=True)]
    sc = scenario(faulty_active, duration=1.5, timing={"period": 0.01, "mode": "realtime"})
    return run(sc, tmp_path_factory.mktemp("runs"))


def test_every_tick_column_has_a_unit_and_a_description(two_controller_run: tuple[dict, Path]) -> None:
    _, run_dir = two_controller_run
    schema = pq.read_schema(run_dir / "ticks.parquet")
    for name in ("tick", "t", "px", "true_qw", "f6", "gamma1", "wall_fz", "active", "overrun",
                 "pid__f1", "faulty__f6", "pid__solve_ms", "faulty__latency_ms", "pid__received"):
        assert name in schema.names, name
    for f in schema:
        meta = f.metadata or {}
        assert meta.get(b"unit") and meta.get(b"description"), f"{f.name} lacks unit or description"
    assert schema.field("px").metadata[b"unit"] == b"m"
    assert schema.field("wx").metadata[b"unit"] == b"rad/s"
    assert schema.field("wall_tz").metadata[b"unit"] == b"N m"
    assert schema.field("faulty__f2").metadata[b"unit"] == b"N"
    assert b"faulty" in schema.field("faulty__f2").metadata[b"description"]
    assert schema.metadata[b"cosim.schema_version"] == str(SCHEMA_VERSION).encode()


def test_an_unknown_column_is_refused_rather_than_written_undescribed(tmp_path: Path) -> None:
    for name in ("mystery", "f0", "true_foo", "pid__bogus", "ceiling_qx"):
        with pytest.raises(UndescribedColumnError, match=name):
            column(name)
    with pytest.raises(UndescribedColumnError):
        TickRecorder(tmp_path, ["t", "mystery"], ["tick"], [], [], flush_every=10)


def test_events_and_manifest_are_strict_json_with_null_and_a_reason(two_controller_run: tuple[dict, Path]) -> None:
    _, run_dir = two_controller_run
    records = [loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]
    missing = [r for r in records if r["event"] == "overrun" and r["missing"]]
    assert missing, "the raising controller left no missing-command overrun"
    assert missing[0]["solve_ms"] is None and missing[0]["null_reasons"]["solve_ms"] == "NaN"
    manifest = loads((run_dir / "manifest.json").read_text())
    assert manifest["schema_version"] == SCHEMA_VERSION and manifest["status"] == "completed"


def test_event_log_writes_non_finite_values_as_null_with_their_path(tmp_path: Path) -> None:
    log = EventLog(tmp_path / "events.jsonl")
    log.write("probe", a=math.nan, b=[1.0, math.inf], c={"d": np.float64(-np.inf)}, e=np.array([np.nan, 2.0]),
              f=np.int64(3))
    log.close()
    (record,) = [loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert record == {"event": "probe", "a": None, "b": [1.0, None], "c": {"d": None}, "e": [None, 2.0], "f": 3,
                      "null_reasons": {"a": "NaN", "b.1": "Infinity", "c.d": "-Infinity", "e.0": "NaN"}}
    with pytest.raises(ValueError, match="NaN"):
        loads('{"x": NaN}')  # the strict parser the test relies on does reject what Python's json accepts


def test_read_run_returns_ticks_with_units_events_and_manifest(two_controller_run: tuple[dict, Path]) -> None:
    manifest, run_dir = two_controller_run
    log = read_run(run_dir)
    assert len(log.ticks) == manifest["ticks"] == 150 and log.complete
    assert log.units["pz"] == "m" and log.ticks.attrs["units"]["solve_ms"] == "ms"
    assert "rotor 1" in log.descriptions["f1"]
    assert set(log.units) == set(log.ticks.columns)
    kinds = list(log.events["event"])
    assert "start" in kinds and kinds[-1] == "end"
    assert log.manifest["run_id"] == manifest["run_id"]
    only = read_run(run_dir, columns=["t", "pz"])
    assert list(only.ticks.columns) == ["t", "pz"] and only.units == {"t": "s", "pz": "m"}
    pd.testing.assert_frame_equal(only.ticks, log.ticks[["t", "pz"]])


def _recorder_with_rows(run_dir: Path, rows: int, flush_every: int) -> TickRecorder:
    rec = TickRecorder(run_dir, ["t", "px"], ["tick"], ["overrun"], ["active"], flush_every=flush_every)
    for k in range(rows):
        f, i, b = rec.row()
        f[0], f[1], i[0], b[0] = k * 0.01, math.sin(k), k, k % 7 == 0
        rec.commit([f"c{k % 3}"])
    return rec


def test_streaming_conversion_writes_row_groups_equal_to_the_parts(tmp_path: Path) -> None:
    rec = _recorder_with_rows(tmp_path, rows=1234, flush_every=100)
    rec.flush()
    rec._writer.shutdown(wait=True)  # every part on disk, as a hard kill after the writes would leave them
    from_parts = load_ticks(tmp_path)
    out = tmp_path / "converted.parquet"
    assert raw.convert(tmp_path / raw.PARTS_DIR, out, rows_per_group=300) == 1234
    meta = pq.ParquetFile(out).metadata
    assert meta.num_rows == 1234 and meta.num_row_groups == 5  # 3 parts (300 rows) per group, then 34
    converted = pd.read_parquet(out)
    pd.testing.assert_frame_equal(converted, from_parts)
    k = np.arange(1234)
    np.testing.assert_array_equal(converted["tick"], k)
    np.testing.assert_allclose(converted["px"], np.sin(k))
    assert list(converted["active"][:4]) == ["c0", "c1", "c2", "c0"] and converted["overrun"].sum() == 177


def test_close_replaces_the_parts_by_one_parquet_file(tmp_path: Path) -> None:
    rec = _recorder_with_rows(tmp_path, rows=250, flush_every=100)
    out = rec.close()
    assert out == tmp_path / "ticks.parquet" and not (tmp_path / raw.PARTS_DIR).exists()
    assert len(pd.read_parquet(out)) == 250
    assert json.loads(json.dumps(read_run(tmp_path).units)) == {"tick": "1", "t": "s", "px": "m", "overrun": "-",
                                                                 "active": "-"}


def test_a_failed_part_write_is_raised_on_the_next_commit_and_what_was_written_stays(tmp_path: Path) -> None:
    rec = _recorder_with_rows(tmp_path, rows=100, flush_every=100)  # part 0 handed to the writer
    deadline = time.monotonic() + 10
    while not (tmp_path / raw.PARTS_DIR / "part-000000.rows").exists():
        assert time.monotonic() < deadline
        time.sleep(0.01)
    saved = tmp_path / "saved"
    (tmp_path / raw.PARTS_DIR).rename(saved)
    (tmp_path / raw.PARTS_DIR).write_text("a file where the parts directory was")  # fails even for root
    for k in range(100):  # part 1 is handed over at the 100th row and fails in the writer thread
        rec.row()[1][0] = 100 + k
        rec.commit(["x"])
    while not rec.failed:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    with pytest.raises(RecordingError, match="part-000001") as raised:
        rec.commit(["x"])
    assert isinstance(raised.value, OSError) and raised.value.errno == errno.ENOTDIR
    rec.commit(["x"])  # raised once; the run is ending
    assert rec.close() == tmp_path / raw.PARTS_DIR  # no conversion after a failure, nothing raised again
    (tmp_path / raw.PARTS_DIR).unlink()
    saved.rename(tmp_path / raw.PARTS_DIR)
    assert list(load_ticks(tmp_path)["tick"]) == list(range(100))


def test_a_failed_event_write_raises_once_then_the_broken_log_drops(tmp_path: Path) -> None:
    log = EventLog(Path("/dev/full"))  # every write: ENOSPC
    with pytest.raises(RecordingError) as raised:
        log.write("start", tick=0)
    assert raised.value.errno == errno.ENOSPC
    log.write("end", tick=1)
    assert log.dropped == 2 and log.count == 0
    log.close()


def test_a_plant_s_own_columns_are_described_by_the_caller(tmp_path: Path) -> None:
    rec = TickRecorder(tmp_path, ["t", "tank_level"], ["tick"], [], [], flush_every=10,
                       described={"tank_level": ("m", "water level of the tank (the plant's own output)")})
    for k in range(25):
        f, i, _ = rec.row()
        f[0], f[1], i[0] = k * 0.1, 2.0, k
        rec.commit([])
    rec.close()
    log = read_run(tmp_path)
    assert log.units["tank_level"] == "m" and "tank" in log.descriptions["tank_level"] and len(log.ticks) == 25


def test_readers_of_a_strict_manifest_take_null_timing(tmp_path: Path) -> None:
    """A controller without a single proposal has null (was NaN) solve times in manifest.json."""
    from cosim.analysis.story import overrun_lines

    (line,) = overrun_lines({"timing": {"c": {"p99_ms": None, "overruns": 0}}, "mode": "lockstep",
                             "period_s": 0.004}, [])
    assert "solve p99 nan ms" in line


def test_the_story_reads_only_its_columns_and_tells_the_same(two_controller_run: tuple[dict, Path]) -> None:
    from cosim.analysis.report import load_run
    from cosim.analysis.story import story, story_column
    from cosim.log import column_names

    _, run_dir = two_controller_run
    names = column_names(run_dir)
    assert names == pq.read_schema(run_dir / "ticks.parquet").names
    full, lean = load_run(run_dir), load_run(run_dir, only=story_column)
    assert set(lean.ticks.columns) < set(full.ticks.columns) and "f6" in lean.ticks.columns
    assert len(lean.ticks.columns) <= 26
    assert story(lean.ticks, lean.events, lean.manifest) == story(full.ticks, full.events, full.manifest)
