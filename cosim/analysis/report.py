"""``cosim report``: the thesis's per-run tables and figures for one or more runs (tables A.3/A.4, 6.1/6.2,
fig. 6.1, overruns), as report.md with PNGs, report.json with every number and index.html (time series with
the run's events, headline tables; :mod:`cosim.analysis.html`).

Also the run-directory reading shared with :mod:`cosim.analysis.compare`: every problem with the input becomes
one :class:`AnalysisError` ``<path>: <what>``, which the CLI prints as one line and exits 2.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cosim.analysis.spectra import amplitude_spectrum, cumulative_rms, spectrum_summary
from cosim.analysis.stats import (
    GROUPS,
    TITLES,
    Signals,
    describe_signals,
    missing_columns,
    overrun_summary,
    sampling_rate,
    signal_groups,
    skip_mask,
    solve_time_stats,
    source_signals,
)
from cosim.analysis.story import story, story_event
from cosim.log.events import EventKind
from cosim.log.streaming import EventLogError, TickSource, as_source, read_events

Progress = Callable[[str], None]


class AnalysisError(Exception):
    """Bad input for ``cosim report`` / ``compare``: the CLI prints ``error: <path>: <what>`` and exits 2."""

    def __init__(self, path: Path | str, what: str) -> None:
        super().__init__(f"{path}: {what}")
        self.path, self.what = Path(path), what


@dataclass
class Run:
    path: Path
    manifest: dict[str, Any]
    ticks: Any  # a pandas DataFrame of the whole run, or a TickSource (load_run(only=...), load_streamed)
    events: list[dict[str, Any]]
    held_out: dict[str, int] = field(default_factory=dict)  # per kind: events counted, not kept (load_streamed)

    @property
    def run_id(self) -> str:
        return str(self.manifest.get("run_id") or self.path.name)

    @property
    def active(self) -> str:
        """The controller active at the start (the manifest's, else the first tick's)."""
        ctrl = self.manifest.get("controllers") or {}
        if isinstance(ctrl, dict) and ctrl.get("active"):
            return str(ctrl["active"])
        if "active" not in self.ticks.columns or not len(self.ticks):
            return "?"
        return str(as_source(self.ticks).column("active")[0])

    @property
    def scenario(self) -> str:
        sc = self.manifest.get("scenario") or {}
        return str(sc.get("name", "?")) if isinstance(sc, dict) else "?"

    @property
    def deadline_ms(self) -> float:
        deadline = self.manifest.get("deadline_s") or self.manifest.get("period_s")
        return float(deadline) * 1e3 if isinstance(deadline, int | float) else float("nan")

    @property
    def controllers(self) -> list[str]:
        """Every controller with a ``<name>__solve_ms`` column, in manifest order where known."""
        listed = [str(c.get("name")) for c in (self.manifest.get("controllers") or {}).get("all", [])
                  if isinstance(c, dict)]
        logged = [c[: -len("__solve_ms")] for c in self.ticks.columns if c.endswith("__solve_ms")]
        return [n for n in listed if n in logged] + [n for n in logged if n not in listed]


def load_run(path: Path | str, only: Callable[[str], bool] | None = None) -> Run:
    """A run directory's manifest, ticks (a DataFrame) and events; :class:`AnalysisError` naming the file
    otherwise. ``only``, for the end-of-run story: just the tick columns it accepts, read on demand (a
    :class:`~cosim.log.streaming.TickSource`), and the events it reads (:func:`~cosim.analysis.story.story_event`)."""
    from cosim.log import column_names
    from cosim.master.recorder import load_ticks

    if only is None:
        return _load(Path(path), load_ticks, None)
    return _load(Path(path), lambda p: TickSource(p, columns=[c for c in column_names(p) if only(c)]), story_event)


def load_streamed(path: Path | str) -> Run:
    """The report's reading of a run, in memory bounded in its length: every tick column, read on demand a few
    at a time (a :class:`~cosim.log.streaming.TickSource`), and every event but the per-tick overruns (tens of
    thousands in a long lockstep run on a busy machine), which are only counted (``Run.held_out``)."""
    return _load(Path(path), TickSource, lambda ev: ev.get("event") != EventKind.OVERRUN)


def _load(path: Path, read_ticks: Callable[[Path], Any], keep: Callable[[dict[str, Any]], bool] | None) -> Run:
    if not path.exists():
        raise AnalysisError(path, "no such directory")
    if not path.is_dir():
        raise AnalysisError(path, "not a run directory (not a directory)")
    mpath = path / "manifest.json"
    if not mpath.exists():
        raise AnalysisError(path, "not a run directory (no manifest.json)")
    try:
        manifest = json.loads(mpath.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise AnalysisError(mpath, f"unreadable manifest ({_short(exc)})") from None
    if not isinstance(manifest, dict):
        raise AnalysisError(mpath, "unreadable manifest (not a JSON object)")
    try:
        ticks = read_ticks(path)
    except FileNotFoundError:
        raise AnalysisError(path, "not a run directory (no ticks.parquet and no ticks.parts/)") from None
    except Exception as exc:  # pyarrow raises its own types for corrupt files
        raise AnalysisError(path / "ticks.parquet", f"unreadable ticks ({_short(exc)})") from None
    missing = missing_columns(list(ticks.columns))
    if missing:
        raise AnalysisError(path / "ticks.parquet", f"not a run log: missing columns {', '.join(missing)}")
    if len(ticks) == 0:
        raise AnalysisError(path / "ticks.parquet", "no ticks")
    held_out: dict[str, int] = {}
    try:
        events = read_events(path / "events.jsonl", keep, held_out)
    except EventLogError as exc:
        raise AnalysisError(path / "events.jsonl", str(exc)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise AnalysisError(path / "events.jsonl", f"unreadable events ({_short(exc)})") from None
    return Run(path, manifest, ticks, events, held_out)


def window(run: Run, skip_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The ticks analysed, as (row mask, their times): after ``skip_s`` of settling; an error when nothing is
    left. Only the time column is read."""
    t = as_source(run.ticks).column("t").astype(float)
    keep = skip_mask(t, skip_s)
    if np.count_nonzero(keep) < 2:
        raise AnalysisError(run.path, f"no ticks after --skip {skip_s:g} s (the run spans "
                                      f"{float(t[-1] - t[0]):.3g} s)")
    return keep, t[keep]


def labels(runs: Sequence[Run], prefer: Sequence[str] = ("active",)) -> list[str]:
    """A distinct label per run: the first of ``prefer`` (``active``, ``scenario``) that tells them apart,
    else the run id (numbered if even those repeat)."""
    for attr in prefer:
        names = [str(getattr(r, attr)) for r in runs]
        if len(set(names)) == len(names):
            return names
    ids = [r.run_id for r in runs]
    if len(set(ids)) == len(ids):
        return ids
    return [f"{rid}#{k + 1}" for k, rid in enumerate(ids)]


def check_skip(skip_s: float) -> None:
    if not (math.isfinite(skip_s) and skip_s >= 0):
        raise AnalysisError("--skip", f"expected a finite number of seconds >= 0, got {skip_s}")


def _short(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:200] or type(exc).__name__


# --- the report --------------------------------------------------------------------------------------------

NAMES = {"median": "median", "mean": "mean", "iqr": "IQR", "range": "range"}
SPECTRUM_GROUPS = ("position_error", "orientation_error", "velocity_error", "angular_velocity_error", "thrust")


def fmt(v: Any) -> str:
    """Four significant digits, '—' for missing or non-finite values (markdown cells)."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.4g}" if math.isfinite(v) else "—"
    return str(v).replace("|", "\\|")


def md_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub markdown table (pandas' to_markdown would need the tabulate package)."""
    lines = ["| " + " | ".join(fmt(h) for h in header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(fmt(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def blocks(parts: Sequence[str]) -> str:
    """Markdown blocks separated by blank lines (a table right after a paragraph would not render)."""
    return "\n".join(p.strip("\n") + "\n" for p in parts if p.strip())


def stat_rows(stats: dict[str, dict[str, dict[str, dict[str, float]]]], keys: Sequence[str]) -> list[list[Any]]:
    """Rows (signal, axis, key × run …) of a thesis-style table, over the union of each group's axes."""
    runs = list(stats)
    rows: list[list[Any]] = []
    for group in GROUPS:
        axes: list[str] = []
        for r in runs:
            axes += [a for a in stats[r].get(group, {}) if a not in axes]
        for k, a in enumerate(axes):
            row: list[Any] = [f"{TITLES[group]} [{GROUPS[group]}]" if k == 0 else "", a]
            row += [stats[r].get(group, {}).get(a, {}).get(key) for key in keys for r in runs]
            rows.append(row)
    return rows


def run_meta(run: Run, label: str, t: np.ndarray, fs: float) -> dict[str, Any]:
    ctrl = run.manifest.get("controllers") or {}
    return {"label": label, "run_id": run.run_id, "path": str(run.path), "scenario": run.scenario,
            "mode": run.manifest.get("mode"), "status": run.manifest.get("status"), "active": run.active,
            "active_at_end": ctrl.get("active_at_end") if isinstance(ctrl, dict) else None,
            "period_s": run.manifest.get("period_s"), "deadline_s": run.manifest.get("deadline_s"),
            "sample_rate_hz": round(fs, 6), "ticks_total": len(run.ticks), "ticks_analysed": len(t),
            "t_start": float(t[0]), "t_end": float(t[-1])}


def solve_samples(run: Run) -> dict[str | None, np.ndarray]:
    """Every tick's solve time (ms): the applied command's (key None) and each controller's own."""
    src = as_source(run.ticks)
    cols = {None: "solve_ms"} if "solve_ms" in src.columns else {}
    return {k: src.column(c).astype(float) for k, c in (cols | {n: f"{n}__solve_ms" for n in run.controllers}).items()}


def solve_times(run: Run) -> dict[str, Any]:
    """Solve-time statistics over the whole run (deadlines apply from the first tick): the applied command's
    and each controller's own, shadow proposals included."""
    stats = {k: solve_time_stats(x, run.deadline_ms) for k, x in solve_samples(run).items()}
    return {"deadline_ms": run.deadline_ms, **({"active": stats.pop(None)} if None in stats else {}),
            "controllers": stats}


def run_result(run: Run, label: str, t: np.ndarray, skip_s: float) -> dict[str, Any]:
    """What report.json says about one run, but its ``stats`` and ``spectra`` (left empty: filled group by
    group, so a long run's signals are never all held at once)."""
    overruns = overrun_summary(run.manifest, run.events, run.held_out)
    src = as_source(run.ticks)
    if "overrun" in src.columns:
        overruns["overrun_ticks"] = int(src.column("overrun").astype(bool).sum())
    return {**run_meta(run, label, t, sampling_rate(t)), "stats": {}, "spectra": {}, "solve_time": solve_times(run),
            "overruns": overruns, "story": story(run.ticks, run.events, run.manifest, skip_s)}


def add_group(result: dict[str, Any], group: str, signals: dict[str, np.ndarray], t: np.ndarray) -> None:
    """One signal group's statistics and spectrum summaries (every analysed tick) into ``result``."""
    fs = sampling_rate(t)
    result["stats"][group] = describe_signals({group: signals})[group]
    result["spectra"][group] = {a: spectrum_summary(x, fs) for a, x in signals.items()}


def analyse_run(run: Run, label: str, skip_s: float) -> tuple[dict[str, Any], Signals]:
    """Everything report.json says about one run, and the signals for the figures (every group at once)."""
    keep, t = window(run, skip_s)
    result = run_result(run, label, t, skip_s)
    src = as_source(run.ticks)
    signals = {g: source_signals(src, g, keep) for g in signal_groups(src.columns)}
    for group, sig in signals.items():
        add_group(result, group, sig, t)
    return result, signals


def spectra_data(signals: dict[str, Signals], group: str, fs: dict[str, float]) -> dict[str, Any]:
    """Per run and axis: (frequencies, amplitude, cumulative RMS) for :func:`plots.spectra`."""
    out: dict[str, Any] = {}
    for label, sig in signals.items():
        out[label] = {}
        for a, x in sig.get(group, {}).items():
            f, amp = amplitude_spectrum(x, fs[label])
            out[label][a] = (f, amp, cumulative_rms(x, fs[label])[1])
    return out


def write_report(run_dirs: Sequence[Path | str], out: Path | None = None, skip_s: float = 2.0,
                 progress: Progress | None = None) -> Path:
    """``cosim report``: tables A.3/A.4, FFT tables 6.1/6.2, solve times (fig. 6.1), overruns; returns the dir.
    Memory stays bounded in the runs' length: the ticks are read a few columns at a time
    (:func:`load_streamed`), one signal group of every run at full resolution at a time, and the HTML's time
    series are decimated per pixel column (:mod:`cosim.analysis.html`)."""
    from cosim.analysis import plots
    from cosim.analysis.html import headline_rows, write_html
    from cosim.analysis.markdown import report_markdown

    step = progress or (lambda _msg: None)
    check_skip(skip_s)
    runs = []
    for d in run_dirs:
        step(f"loading {d}")
        runs.append(load_streamed(d))
    names = labels(runs)
    windows, results = [], []
    for run, label in zip(runs, names):
        step(f"analysing {label}")
        windows.append(window(run, skip_s))
        results.append(run_result(run, label, windows[-1][1], skip_s))
    out = make_out_dir(out if out is not None else default_out(runs))
    figures = _group_figures(out, runs, windows, results, step)
    step("solve times")
    hist = {(f"{label}: " if len(runs) > 1 else "") + (n or "applied"): x
            for run, label in zip(runs, names) for n, x in solve_samples(run).items()}
    deadline = next((r.deadline_ms for r in runs if math.isfinite(r.deadline_ms)), 4.0)
    figures["solve_ms"] = plots.solve_histogram(out / "solve_ms.png", hist, deadline).name
    report = {"kind": "report", "generated_utc": _utc_now(), "skip_s": skip_s, "runs": results, "figures": figures}
    write_json(out / "report.json", report)
    (out / "report.md").write_text(report_markdown(report, headline_rows(runs, names, skip_s)), encoding="utf-8")
    step("index.html")
    write_html(out / "index.html", runs, names, results, skip_s)
    return out


def _group_figures(out: Path, runs: Sequence[Run], windows: Sequence[tuple[np.ndarray, np.ndarray]],
                   results: Sequence[dict[str, Any]], step: Progress) -> dict[str, str]:
    """Group by group, every run's signals of that group alone: their statistics and spectra into ``results``,
    the box plot and the spectra figure. Returns figure key -> file name (box plots first, as in report.md)."""
    from cosim.analysis import plots

    boxes: dict[str, str] = {}
    ffts: dict[str, str] = {}
    fs = {r["label"]: r["sample_rate_hz"] for r in results}
    for group in GROUPS:
        data: dict[str, dict[str, np.ndarray]] = {}
        for run, (keep, t), res in zip(runs, windows, results):
            if group in signal_groups(run.ticks.columns):
                data[res["label"]] = source_signals(as_source(run.ticks), group, keep)
                add_group(res, group, data[res["label"]], t)
        if data:
            step(f"box plot {group}")
            boxes[f"box_{group}"] = plots.boxplot(out / f"box_{group}.png", TITLES[group],
                                                  f"{TITLES[group]} [{GROUPS[group]}]", data).name
        if group in SPECTRUM_GROUPS:
            step(f"spectra {group}")
            signals = {lab: {group: sig} for lab, sig in data.items()}
            ffts[f"fft_{group}"] = plots.spectra(out / f"fft_{group}.png", TITLES[group], GROUPS[group],
                                                 spectra_data(signals, group, fs)).name
    return boxes | ffts


# --- output helpers ----------------------------------------------------------------------------------------

def default_out(runs: Sequence[Run]) -> Path:
    """``<run>/report/`` for one run, ``reports/<timestamp>/`` (in the working directory) for several."""
    if len(runs) == 1:
        return runs[0].path / "report"
    return Path("reports") / time.strftime("%Y%m%d-%H%M%S")


def make_out_dir(out: Path) -> Path:
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise AnalysisError(out, f"cannot write the report here ({_short(exc)})") from None
    return out


def write_json(path: Path, data: Any) -> None:
    path.write_text(json.dumps(_finite_json(data), indent=1, allow_nan=False) + "\n", encoding="utf-8")


def _finite_json(x: Any) -> Any:
    """NaN / inf become null, numpy scalars plain numbers: report.json is strict JSON."""
    if isinstance(x, dict):
        return {str(k): _finite_json(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite_json(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _utc_now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
