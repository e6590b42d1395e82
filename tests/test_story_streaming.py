"""The end-of-run story and the headline table read only the few tick columns they need (bounded
memory), and tell the same numbers as a plain pandas computation over the whole table (kept here as the
reference): phase spans, controllers, tick and overrun counts, maxima, medians and percentiles exactly, RMS to
1e-12 relative. Checked on a real run log (the PID shadow scenario: an effect switch and a swap), read from
ticks.parquet, from its raw parts (a run killed hard) and from a DataFrame; and on hard value sets (ties, infinities,
subnormals, adjacent floats), which must reach numpy bit for bit from each of the three.
"""

from __future__ import annotations

import itertools
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cosim.analysis.report import load_run
from cosim.analysis.story import BUMP_WINDOW_S, bumps, headline, marks, phases, story, story_column
from cosim.log import parts
from cosim.log.streaming import TickSource
from cosim.master.summary import position_error_mm, tracking_error
from cosim.scenario import load_scenario
from tests.master_helpers import REPO, run

RMS_RTOL = 1e-12


# --- the reference: the whole-table computation the streaming one replaced ------------------------------------
def _ref_phases(ticks: pd.DataFrame, events: list[dict[str, Any]], skip_s: float = 1.0) -> list[dict[str, Any]]:
    t = ticks["t"].to_numpy(dtype=float)
    active = ticks["active"].astype(str).to_numpy()
    cuts = {float(t[0]), *(m.t for m in marks(events))}
    cuts |= {float(t[k]) for k in np.flatnonzero(active[1:] != active[:-1]) + 1}
    edges = [*sorted(c for c in cuts if t[0] <= c <= t[-1]), float(t[-1]) + 1e-9]
    overrun = ticks["overrun"].to_numpy(dtype=bool)
    out = []
    for a, b in itertools.pairwise(edges):
        sel = (t >= max(a, skip_s if a <= t[0] else a)) & (t < b)
        if sel.sum() < 2:
            continue
        err = position_error_mm(ticks[sel])
        half = err[len(err) // 2:]
        names, counts = np.unique(active[sel], return_counts=True)
        out.append({"t0": a, "t1": min(b, float(t[-1])), "active": str(names[np.argmax(counts)]),
                    "settled": {ax: float(np.median(half[:, i])) for i, ax in enumerate("xyz")},
                    "rms": {ax: float(np.sqrt(np.mean(err[:, i] ** 2))) for i, ax in enumerate("xyz")},
                    "max": {ax: float(np.max(np.abs(err[:, i]))) for i, ax in enumerate("xyz")},
                    "overruns": int(overrun[(t >= a) & (t < b)].sum()), "ticks": int(((t >= a) & (t < b)).sum())})
    return out


def _ref_bumps(ticks: pd.DataFrame, events: list[dict[str, Any]], period_s: float) -> list[tuple[float, float]]:
    f = ticks[[f"f{i}" for i in range(1, 7)]].to_numpy(dtype=float)
    step = np.max(np.abs(np.diff(f, axis=0)), axis=1)
    t = ticks["t"].to_numpy(dtype=float)
    out = []
    for m in marks(events):
        if m.kind in ("swap", "failover"):
            k = int(np.searchsorted(t, m.t - 1e-9))
            before = step[max(0, k - 1 - int(BUMP_WINDOW_S / period_s)):k - 1]
            out.append((float(np.max(step[k - 1:k + 2])), float(np.median(before))))
    return out


def _ref_headline(ticks: pd.DataFrame, skip_s: float) -> dict[str, dict[str, dict[str, float]]]:
    t = ticks["t"].to_numpy(dtype=float)
    rows = ticks[t - t[0] >= skip_s - 1e-9]
    active = rows["active"].astype(str).to_numpy()
    out: dict[str, dict[str, dict[str, float]]] = {}
    for name in dict.fromkeys(active):
        err = position_error_mm(rows[active == name])
        out[name] = {}
        for i, a in enumerate("xyz"):
            p25, p50, p75 = np.percentile(err[:, i], [25, 50, 75])
            out[name][a] = {"median": float(p50), "iqr": float(p75 - p25),
                            "rms": float(np.sqrt(np.mean(err[:, i] ** 2))), "max": float(np.max(np.abs(err[:, i]))),
                            "n": int(err[:, i].size)}
    return out


# --- a real run log, three ways to read it ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def shadow_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The PID shadow scenario for 12 s: force offsets at 4 s, the swap to pid_stiff at 8 s."""
    _, run_dir = run(load_scenario(REPO / "scenarios" / "pid_shadow.toml"), tmp_path_factory.mktemp("runs"),
                     fleet="inprocess")
    return Path(run_dir)


def _as_parts(run_dir: Path, out: Path) -> Path:
    """A copy of the run as a hard kill leaves it: raw parts (of 1000 rows), no ticks.parquet."""
    shutil.copytree(run_dir, out)
    table = pq.read_table(out / "ticks.parquet")
    (out / "ticks.parquet").unlink()
    kinds = {"float": [], "int": [], "bool": [], "str": []}  # type: dict[str, list[str]]
    for f in table.schema:
        kind = ("float" if f.type == "double" else "int" if str(f.type).startswith("int")
                else "bool" if f.type == "bool" else "str")
        kinds[kind].append(f.name)
    d = out / parts.PARTS_DIR
    d.mkdir()
    parts.write_schema(d, kinds)
    df = table.to_pandas()
    for k, start in enumerate(range(0, len(df), 1000)):
        chunk = df.iloc[start:start + 1000]
        parts.write_part(d / f"part-{k:06d}", chunk[kinds["float"]].to_numpy(dtype=np.float64),
                         chunk[kinds["int"]].to_numpy(dtype=np.int64), chunk[kinds["bool"]].to_numpy(dtype=bool),
                         [chunk[c].astype(str).tolist() for c in kinds["str"]])
    return out


def _sources(run_dir: Path, tmp: Path) -> dict[str, Any]:
    parts_dir = _as_parts(run_dir, tmp / "killed")
    return {"parquet": load_run(run_dir, only=story_column).ticks,
            "parts": load_run(parts_dir, only=story_column).ticks, "frame": load_run(run_dir).ticks}


def test_the_streamed_story_tells_the_numbers_of_the_whole_table(shadow_run: Path, tmp_path: Path) -> None:
    full = load_run(shadow_run)
    ref, ref_bumps = _ref_phases(full.ticks, full.events), _ref_bumps(full.ticks, full.events, 0.004)
    assert len(ref) == 3 and [p["active"] for p in ref] == ["pid", "pid", "pid_stiff"] and len(ref_bumps) == 1
    for name, ticks in _sources(shadow_run, tmp_path).items():
        got = phases(ticks, full.events)
        assert len(got) == len(ref), name
        for p, r in zip(got, ref, strict=True):
            assert (p.t0, p.t1, p.active, p.overruns, p.ticks) == (r["t0"], r["t1"], r["active"], r["overruns"],
                                                                   r["ticks"]), name
            assert p.settled_mm == r["settled"] and p.max_mm == r["max"], name  # exact
            for a in "xyz":
                assert math.isclose(p.rms_mm[a], r["rms"][a], rel_tol=RMS_RTOL), (name, a)
        assert [(b.step_n, b.typical_n) for b in bumps(ticks, full.events, 0.004)] == ref_bumps, name
        assert story(ticks, full.events, full.manifest) == story(full.ticks, full.events, full.manifest), name


def test_the_streamed_headline_is_the_whole_table_s(shadow_run: Path, tmp_path: Path) -> None:
    full = load_run(shadow_run)
    ref = _ref_headline(full.ticks, 1.0)
    assert list(ref) == ["pid", "pid_stiff"]
    for name, ticks in _sources(shadow_run, tmp_path).items():
        got = headline(ticks, 1.0)
        assert list(got) == list(ref), name
        for ctrl, a in itertools.product(ref, "xyz"):
            g, r = got[ctrl][a], ref[ctrl][a]
            assert (g["median"], g["iqr"], g["max"], g["n"]) == (r["median"], r["iqr"], r["max"], r["n"]), (name, ctrl)
            assert math.isclose(g["rms"], r["rms"], rel_tol=RMS_RTOL), (name, ctrl, a)


# --- hard values: read bit for bit from each source, so numpy's statistics of them are the reference's ------
HARD = {
    "ties": np.repeat([3.0, -1.0, 7.5], [20_000, 15_000, 30_001]),
    "wide range": np.r_[np.linspace(-1e300, 1e300, 7), np.full(50_000, 1e-300), np.arange(30_000) * 1e-310],
    "infinities": np.r_[np.full(10, -np.inf), np.random.default_rng(1).normal(size=40_000), np.full(7, np.inf)],
    "heavy tails": np.random.default_rng(2).standard_cauchy(90_001),
    "adjacent floats": np.r_[np.ones(40_000), np.full(40_001, np.nextafter(1.0, 2.0))],
    "signed zeros and a NaN": np.r_[np.zeros(500), -np.zeros(501), np.nan],
}


def _hard_log(tmp: Path, x: np.ndarray) -> dict[str, Any]:
    """A tick log whose x error is ``x`` (mm), as ticks.parquet (several row groups), raw parts and a frame."""
    n = len(x)
    cols: dict[str, Any] = {"t": np.arange(n) * 0.004, **{f"{w}_p{a}": np.zeros(n) for w in ("true", "ref")
                                                          for a in "xyz"}}
    cols["true_px"] = np.random.default_rng(0).permutation(x) / 1e3
    cols["active"] = np.where(np.arange(n) < n // 3, "pid", "pid_stiff")  # row groups differ in dictionary
    merged = tmp / "merged"
    merged.mkdir()
    pq.write_table(pa.table(cols), merged / "ticks.parquet", row_group_size=7_000)
    return {"parquet": merged, "parts": _as_parts(merged, tmp / "killed"), "frame": pd.DataFrame(cols)}


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")  # 1e300 squared: inf, as meant
@pytest.mark.parametrize("name", sorted(HARD))
def test_hard_values_reach_numpy_bit_for_bit_from_every_source(name: str, tmp_path: Path) -> None:
    logs = _hard_log(tmp_path, HARD[name])
    frame = logs["frame"]
    ref = _ref_tracking_error(frame, -1.0)
    for kind, log in logs.items():
        src = TickSource(frame=log) if kind == "frame" else TickSource(log)
        got = src.read(["true_px", "active", "no such column"])
        assert list(got) == ["true_px", "active"], kind
        assert got["true_px"].dtype == np.float64 and got["true_px"].tobytes() == frame["true_px"].to_numpy().tobytes()
        assert got["active"].tolist() == frame["active"].tolist(), kind
        summary = tracking_error(log, -1.0)
        for a, k in itertools.product("xyz", ("median_mm", "iqr_mm", "rms_mm", "max_abs_mm")):
            assert np.array_equal(summary[a][k], ref[a][k], equal_nan=True), (kind, a, k)


def test_a_nan_makes_the_median_nan_as_numpy_does() -> None:
    n = 5
    zeros = {f"{w}_p{a}": np.zeros(n) for w in ("true", "ref") for a in "xyz"}
    ticks = pd.DataFrame({"t": np.arange(n) * 0.004, **zeros})
    ticks.loc[2, "true_py"] = np.nan
    got = tracking_error(ticks, 0.0)
    assert math.isnan(got["y"]["median_mm"]) and math.isnan(float(np.median([0.0, np.nan, 0.0])))
    assert got["x"]["median_mm"] == 0.0


def test_a_long_log_s_columns_are_read_whole_and_only_those_asked(tmp_path: Path) -> None:
    n = 3 * parts.ROWS_PER_GROUP + 17
    table = pa.table({"t": np.arange(n) * 0.004, "x": np.ones(n)})
    pq.write_table(table, tmp_path / "ticks.parquet", row_group_size=parts.ROWS_PER_GROUP)
    src = TickSource(tmp_path)
    assert len(src) == n and src.columns == ["t", "x"]
    got = src.read(["t"])
    assert list(got) == ["t"] and np.array_equal(got["t"], np.arange(n) * 0.004)


def _ref_tracking_error(ticks: pd.DataFrame, skip_s: float = 1.0) -> dict[str, dict[str, float]]:
    e = position_error_mm(ticks, skip_s if (ticks["t"] >= skip_s).any() else -np.inf)
    return {a: {"median_mm": float(np.median(e[:, i])), "iqr_mm": float(np.subtract(*np.percentile(e[:, i], [75, 25]))),
                "rms_mm": float(np.sqrt(np.mean(e[:, i] ** 2))), "max_abs_mm": float(np.max(np.abs(e[:, i])))}
            for i, a in enumerate("xyz")}


def test_the_streamed_run_summary_is_the_whole_table_s(shadow_run: Path, tmp_path: Path) -> None:
    """``cosim run``'s tracking-error table (cosim.master.summary), from the run directory or a DataFrame."""
    full = load_run(shadow_run).ticks
    for skip in (1.0, 99.0):  # 99 s: longer than the run, so every tick counts
        ref = _ref_tracking_error(full, skip)
        killed = _as_parts(shadow_run, tmp_path / f"k{skip}")
        for got in (tracking_error(shadow_run, skip), tracking_error(killed, skip), tracking_error(full, skip)):
            for a in "xyz":
                assert {k: got[a][k] for k in ("median_mm", "iqr_mm", "max_abs_mm")} == \
                    {k: ref[a][k] for k in ("median_mm", "iqr_mm", "max_abs_mm")}, (skip, a)
                assert math.isclose(got[a]["rms_mm"], ref[a]["rms_mm"], rel_tol=RMS_RTOL)
