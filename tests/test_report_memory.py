"""The report of a long run in bounded memory: it reads the tick table a few columns at a time (never the whole
table), its figures keep each pixel column's smallest and largest sample (a one-tick spike survives), and its
numbers are those of the whole-table analysis.

The run: a real 2 s lockstep run (an effect switched, a swap, two controllers) tiled to 20 s (5000 ticks, more
than the figures' 2 x PIXELS points, so they are decimated) as benchmarks/mcap.py tiles its runs, with one
tick's solve time of the shadow controller raised to 10x its median, and three overrun events added (the
per-tick kind the report counts without keeping).
"""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from benchmarks.mcap import tile
from cosim.analysis.html import PIXELS
from cosim.analysis.report import load_run, write_json, write_report
from cosim.analysis.spectra import spectrum_summary
from cosim.analysis.stats import (
    after_skip,
    describe_signals,
    error_signals,
    minmax_indices,
    overrun_summary,
    pixel_buckets,
    sampling_rate,
    solve_time_stats,
)
from cosim.analysis.story import story
from cosim.log.streaming import TickSource
from tests.master_helpers import run, scenario

SPIKE_ROW = 3001  # odd: the stride-2 decimation this replaces would have dropped it
SKIP_S = 0.5


@pytest.fixture(scope="module")
def long_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, float]:
    """(run directory, the spike's solve time in ms)."""
    tmp = tmp_path_factory.mktemp("report_memory")
    ctrls: list[dict[str, Any]] = [{"name": "pid", "module": "controllers.geometric", "active": True},
                                   {"name": "stiff", "module": "controllers.geometric",
                                    "params": {"position_frequency": 4.5}}]
    sc = scenario(ctrls, name="long", duration=2.0, events=[
        {"at": 0.8, "action": "set_effect", "effect": "force_offset",
         "params": {"enabled": True, "offsets": [0.0, 0.0, 2.6, 0.0, 0.0, 2.6]}},
        {"at": 1.4, "action": "swap", "controller": "stiff"}])
    manifest, base = run(sc, tmp / "base")
    assert manifest["status"] == "completed"
    with (base / "events.jsonl").open("a", encoding="utf-8") as f:  # per-tick overruns, however idle the machine
        for tick in (101, 202, 303):
            f.write(json.dumps({"event": "overrun", "tick": tick, "t": tick * 0.004, "controller": "pid"}) + "\n")
    run_dir = tile(base, tmp / "tiled", 20.0)
    table = pq.read_table(run_dir / "ticks.parquet")
    solve = table.column("stiff__solve_ms").to_numpy().copy()
    spike = 10 * float(np.nanmedian(solve))
    solve[SPIKE_ROW] = spike
    i = table.schema.get_field_index("stiff__solve_ms")
    pq.write_table(table.set_column(i, table.schema.field(i), pa.array(solve)), run_dir / "ticks.parquet",
                   row_group_size=1000)
    return run_dir, spike


def _figures(html: str) -> dict[str, list[dict[str, Any]]]:
    """The traces of every Plotly figure on the page (div id -> traces), typed arrays decoded."""
    decoder = json.JSONDecoder()
    out = {}
    for m in re.finditer(r'Plotly\.newPlot\(\s*"([^"]+)",\s*', html):
        out[m.group(1)] = decoder.raw_decode(html, m.end())[0]
    return out


def _values(v: Any) -> np.ndarray:
    if isinstance(v, dict):  # plotly's base64 typed array
        return np.frombuffer(base64.b64decode(v["bdata"]), dtype=np.dtype(v["dtype"])).astype(float)
    return np.asarray(v, dtype=float)


def test_minmax_keeps_every_buckets_extremes_in_order() -> None:
    rng = np.random.default_rng(1)
    y = rng.normal(size=10_007)
    y[4321], y[777] = 40.0, -35.0
    y[9000:9010] = np.nan
    buckets = pixel_buckets(y.size, 500)
    k = minmax_indices(y, buckets)
    assert np.all(np.diff(k) > 0) and k.size <= 1000  # time order, 2 per bucket at most
    assert {4321, 777} <= set(k.tolist())
    for b in np.unique(buckets):
        inside = y[buckets == b]
        kept = y[k[buckets[k] == b]]
        if np.isfinite(inside).any():
            assert np.nanmax(kept) == np.nanmax(inside) and np.nanmin(kept) == np.nanmin(inside)
    assert np.array_equal(minmax_indices(y[:900], pixel_buckets(900, 500)), np.arange(900))  # fits: all kept


def test_a_one_tick_spike_survives_into_the_html_figure(long_run: tuple[Path, float], tmp_path: Path) -> None:
    run_dir, spike = long_run
    out = write_report([run_dir], tmp_path / "report", skip_s=SKIP_S)
    t = TickSource(run_dir).column("t")
    assert spike < 1e3 * json.loads((run_dir / "manifest.json").read_text())["deadline_s"]  # drawn, not clipped
    traces = _figures((out / "index.html").read_text())
    solve = next(tr for tr in traces["fig-solve_times"] if tr["name"].endswith(": stiff"))
    x, y = _values(solve["x"]), _values(solve["y"])
    assert 1000 < x.size <= 2 * PIXELS < len(t)  # decimated
    assert y.max() == round(spike, 4) and x[np.argmax(y)] == t[SPIKE_ROW]
    for figure in traces.values():
        for tr in figure:
            if tr.get("mode") == "lines":
                assert _values(tr["x"]).size <= 2 * PIXELS, tr["name"]


def _reference(run_dir: Path, skip_s: float) -> dict[str, Any]:
    """report.json's numbers the way the whole-table analysis makes them: a DataFrame of every column, all
    events."""
    whole = load_run(run_dir)
    rows = after_skip(whole.ticks, skip_s)
    signals = error_signals(rows)
    fs = sampling_rate(rows["t"].to_numpy(dtype=float))
    deadline = whole.deadline_ms
    overruns = overrun_summary(whole.manifest, whole.events)
    overruns["overrun_ticks"] = int(whole.ticks["overrun"].sum())
    solve = {"deadline_ms": deadline,
             "active": solve_time_stats(whole.ticks["solve_ms"].to_numpy(dtype=float), deadline),
             "controllers": {n: solve_time_stats(whole.ticks[f"{n}__solve_ms"].to_numpy(dtype=float), deadline)
                             for n in whole.controllers}}
    return {"ticks_total": len(whole.ticks), "ticks_analysed": len(rows), "sample_rate_hz": round(fs, 6),
            "stats": describe_signals(signals),
            "spectra": {g: {a: spectrum_summary(x, fs) for a, x in axes.items()} for g, axes in signals.items()},
            "solve_time": solve, "overruns": overruns, "story": story(whole.ticks, whole.events, whole.manifest,
                                                                         skip_s)}


def test_report_reads_a_few_columns_at_a_time_and_gives_the_whole_table_numbers(
        long_run: tuple[Path, float], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    run_dir, _ = long_run
    widest: list[int] = []
    read = TickSource.read

    def counted(self: TickSource, columns: Any) -> dict[str, np.ndarray]:
        widest.append(len([c for c in dict.fromkeys(columns) if c in self.columns]))
        return read(self, columns)

    def whole_table(*_args: Any, **_kw: Any) -> None:
        raise AssertionError("the report loaded the whole tick table")

    monkeypatch.setattr(TickSource, "read", counted)
    monkeypatch.setattr("cosim.master.recorder.load_ticks", whole_table)
    out = write_report([run_dir], tmp_path / "report", skip_s=SKIP_S)
    monkeypatch.undo()
    columns = len(TickSource(run_dir).columns)
    assert columns > 100 and 0 < max(widest) <= 6  # 6 rotor forces, or true/ref x, y, z at most
    got = json.loads((out / "report.json").read_text())["runs"][0]
    write_json(tmp_path / "reference.json", _reference(run_dir, SKIP_S))
    ref = json.loads((tmp_path / "reference.json").read_text())
    assert got["overruns"]["overrun_events"] >= 30  # 3 per 2 s copy, counted without being kept
    assert {k: got[k] for k in ref} == ref
