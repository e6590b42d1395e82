"""A sweep's results: one JSON record per variant (the resume state), the table, and the summary plots.

``<out>/results/<key>.json`` is written by the driver as each run finishes, so an interrupted sweep loses
only the runs in flight. The table ``<out>/results.parquet`` has one row per variant of the *current* sweep
file, in variant order: identity (``index key run_id status controller module controller_params seed``), one
column per swept path (its value; arrays and tables as compact JSON text), the tracking-error statistics
(``e_<axis>_{median,iqr,rms,max_abs}_mm``, ``e_rms_mm`` = RMS of |e|, ``e_iqr_max_mm``), timing from the
manifest (solve and latency percentiles of the active controller, overruns / missed cycles / invalid / late
summed over controllers, ``timing_json``), wall-clock figures, ``host`` and ``error``.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cosim.sweep.runner import AXES, COMPLETED, STATS, identity
from cosim.sweep.variants import Sweep, Variant

RESULTS_DIR = "results"
TABLE = "results.parquet"
PLOTS_DIR = "plots"
#: Columns that do not depend on the wall clock or the machine: equal for equal seeds whatever the engine
#: (lockstep mode). Swept parameter columns are deterministic too (see :func:`deterministic_columns`).
DETERMINISTIC = ("index", "key", "run_id", "status", "controller", "module", "controller_params", "seed", "mode",
                 "ticks", "sim_time_s", "stop_reason",
                 *(f"e_{a}_{s}" for a in AXES for s in STATS), "e_rms_mm", "e_iqr_max_mm")
_ORDER = ("index", "key", "run_id", "status", "controller", "module", "controller_params", "seed")
_AFTER = (*(f"e_{a}_{s}" for a in AXES for s in STATS), "e_rms_mm", "e_iqr_max_mm", "mode", "ticks", "sim_time_s",
          "stop_reason", "solve_p50_ms", "solve_p99_ms", "solve_max_ms", "latency_p50_ms", "latency_p99_ms",
          "overruns", "missed_cycles", "invalid", "late", "wall_time_s", "real_time_factor", "job_s", "host", "error",
          "timing_json")


class ResultStore:
    """``<out>/results/<key>.json``: a row per variant that ran (the last attempt)."""

    def __init__(self, out_dir: Path) -> None:
        self.dir = Path(out_dir) / RESULTS_DIR
        self.dir.mkdir(parents=True, exist_ok=True)

    def path(self, key: str) -> Path:
        return self.dir / f"{key}.json"

    def load(self, key: str) -> dict[str, Any] | None:
        try:
            row: dict[str, Any] = json.loads(self.path(key).read_text())
        except (OSError, ValueError):
            return None
        return row

    def finished(self, key: str) -> bool:
        row = self.load(key)
        return row is not None and row.get("status") == COMPLETED

    def save(self, row: dict[str, Any]) -> None:
        path = self.path(row["key"])
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(json.dumps(row, sort_keys=True, default=str) + "\n")
        os.replace(tmp, path)  # atomic: a killed sweep never leaves half a record


def _cell(value: Any) -> Any:
    if value is None or isinstance(value, bool | int | float | str):
        return value
    return json.dumps(value, separators=(",", ":"), sort_keys=True)


def _normalise(values: list[Any]) -> list[Any]:
    """One type per column: numbers stay numbers, anything mixed becomes text (parquet needs one type)."""
    present = [v for v in values if v is not None]
    if all(isinstance(v, bool) for v in present) or all(isinstance(v, str) for v in present):
        return values
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        return [float(v) if v is not None else np.nan for v in values]
    return [v if v is None or isinstance(v, str) else json.dumps(v) for v in values]


def build_table(sweep: Sweep, rows: Sequence[dict[str, Any] | None]) -> pd.DataFrame:
    """The table of the current sweep's variants (``rows[i]`` for ``sweep.variants[i]``, None: not run)."""
    records = []
    for variant, row in zip(sweep.variants, rows):
        record: dict[str, Any] = dict(row or {"status": "not run"})
        record.update(identity(variant))  # identity from the current file (indices may have moved)
        params = record.pop("params")
        for path in sweep.swept:
            record[path] = _cell(params.get(path))
        records.append(record)
    df = pd.DataFrame.from_records(records)
    for path in sweep.swept:
        if path in df:
            df[path] = _normalise(df[path].tolist())
    for col in ("error", "stop_reason", "mode", "host", "timing_json"):
        if col in df:
            df[col] = df[col].astype(object).where(df[col].notna(), None)
    first = [c for c in (*_ORDER, *sweep.swept, *_AFTER) if c in df.columns]
    return df[first + [c for c in df.columns if c not in first]]


def deterministic_columns(df: pd.DataFrame, sweep: Sweep | None = None) -> pd.DataFrame:
    """The columns equal across engines and machines for equal seeds (lockstep), plus the swept ones."""
    swept = list(sweep.swept) if sweep is not None else [c for c in df.columns if "." in c or "[" in c]
    return df[[c for c in (*DETERMINISTIC, *swept) if c in df.columns]]


def write_table(df: pd.DataFrame, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.parquet")
    df.to_parquet(tmp, index=False)
    os.replace(tmp, path)
    return path


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_")[:80] or "param"


def _is_numeric(series: pd.Series) -> bool:
    return bool(pd.api.types.is_numeric_dtype(series)) and not pd.api.types.is_bool_dtype(series)


def plot_summary(df: pd.DataFrame, sweep: Sweep, out_dir: Path) -> list[Path]:
    """PNG figures under ``<out>/plots/``: the error against each swept parameter per controller, and the
    error distribution per controller. Only completed runs are drawn; nothing is drawn without one."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = df[df["status"] == COMPLETED] if "status" in df else df.iloc[0:0]
    if done.empty or "e_rms_mm" not in done:
        return []
    plots = Path(out_dir) / PLOTS_DIR
    plots.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    metrics = (("e_rms_mm", "RMS |e| (mm)"), ("e_iqr_max_mm", "largest per-axis IQR (mm)"))
    controllers = list(dict.fromkeys(done["controller"]))
    for path in sweep.swept:
        if path not in done:
            continue
        numeric = _is_numeric(done[path])
        categories = list(dict.fromkeys(done[path])) if not numeric else []
        fig, axes = plt.subplots(1, 2, figsize=(10, 4), dpi=90)
        for ax, (metric, label) in zip(axes, metrics):
            for ctrl in controllers:
                sub = done[done["controller"] == ctrl]
                groups = sub.groupby(path, sort=True)[metric]
                stats = groups.agg(["mean", "min", "max"])
                x = stats.index.to_numpy(dtype=float) if numeric else np.array(
                    [categories.index(v) for v in stats.index], dtype=float)
                order = np.argsort(x)
                x = x[order]
                mean, lo, hi = (stats[c].to_numpy()[order] for c in ("mean", "min", "max"))
                ax.errorbar(x, mean, yerr=[mean - lo, hi - mean], marker="o", capsize=3, label=ctrl)
            ax.set_xlabel(path)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            if not numeric:
                ax.set_xticks(range(len(categories)))
                ax.set_xticklabels([str(c)[:24] for c in categories], rotation=20, ha="right", fontsize=7)
        axes[0].legend(title="controller", fontsize=8)
        fig.suptitle(f"{sweep.name}: tracking error vs {path} (after {sweep.spec.settle:g} s; mean, min–max)")
        fig.tight_layout()
        target = plots / f"error_vs_{_slug(path)}.png"
        fig.savefig(target)
        plt.close(fig)
        written.append(target)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), dpi=90)
    for ax, (metric, label) in zip(axes, metrics):
        data = [done[done["controller"] == c][metric].dropna().to_numpy() for c in controllers]
        ax.boxplot(data, tick_labels=controllers)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{sweep.name}: tracking error per controller over {len(done)} runs")
    fig.tight_layout()
    target = plots / "error_by_controller.png"
    fig.savefig(target)
    plt.close(fig)
    written.append(target)
    return written


def variants_manifest(sweep: Sweep) -> dict[str, Any]:
    """What ``<out>/sweep.json`` records: the sweep file, the base scenario and every variant's parameters."""
    def entry(v: Variant) -> dict[str, Any]:
        return {"index": v.index, "key": v.key, "run_id": v.run_id, "params": v.params}

    return {"sweep": str(sweep.path), "name": sweep.name, "scenario": str(sweep.scenario_path),
            "settle_s": sweep.spec.settle, "swept": sweep.swept, "duplicates_dropped": sweep.duplicates,
            "variants": [entry(v) for v in sweep.variants]}
