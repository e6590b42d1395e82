"""Compare two benchmark results (``cosim bench compare OLD NEW``): the ratio NEW / OLD of every timing figure,
with a bootstrap confidence interval where both results carry the raw samples.

A result is a ``benchmarks/results/<name>.json`` document (``benchmarks/common.py``); OLD and NEW may also be
directories of them (``benchmarks/baseline`` vs ``benchmarks/results``), matched by file name. *Figures* are the
numeric leaves whose key (or whose parent's key) carries a time unit (``p50_us``, ``master_us.p99``), plus
counts and rates that are timing outcomes (``overruns``, ``real_time_factor``, ``instructions`` …); ``--all``
shows every number. A dict with raw ``samples_us`` (``_ms``, ``_ns``) beside its statistics gets a 95 %
percentile-bootstrap interval of each ratio (1000 resamplings, fixed seed). Verdicts, lower is better except
``real_time_factor``, with ``threshold`` t (default 5 %): ``slower`` / ``faster`` when the whole interval is
beyond 1 ± t, ``same`` within, ``~`` straddling; without an interval ``slower?`` / ``faster?`` from the ratio
alone. Which sections are never figures, and the rest of the rules: docs/timing.md.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

NEVER = {"machine", "targets", "thesis", "meets", "benchmark", "description"}
UNIT = re.compile(r"_(ns|us|ms|s)$")
UNIT_SCALE = {"ns": 1e-9, "us": 1e-6, "ms": 1e-3, "s": 1.0}
STATS = {"p50": 50.0, "median": 50.0, "p90": 90.0, "p95": 95.0, "p99": 99.0, "max": 100.0, "mean": -1.0}
OUTCOMES = {"overruns", "missed_cycles", "late", "invalid", "real_time_factor", "instructions", "ratio",
            "overrun_rate"}
HIGHER_IS_BETTER = {"real_time_factor"}
CONFIG = re.compile(r"(^|_)(step|period|deadline|duration|timeout|target)(_|$)")


@dataclass
class Row:
    figure: str
    old: float
    new: float
    ci: tuple[float, float] | None = None
    higher_is_better: bool = False

    @property
    def ratio(self) -> float:
        if self.old == 0:
            return 1.0 if self.new == 0 else math.inf
        return self.new / self.old

    def verdict(self, threshold: float = 0.05) -> str:
        lo_bad, hi_bad = ("faster", "slower") if not self.higher_is_better else ("slower", "faster")
        if self.ci is not None:
            lo, hi = self.ci
            if lo > 1 + threshold:
                return hi_bad
            if hi < 1 - threshold:
                return lo_bad
            if lo >= 1 - threshold and hi <= 1 + threshold:
                return "same"
            return "~"
        r = self.ratio
        if r > 1 + threshold:
            return hi_bad + "?"
        if r < 1 - threshold:
            return lo_bad + "?"
        return "same?"

    def worse_by(self) -> float:
        """The ratio a regression check should use: the interval's favourable end when there is one."""
        if self.higher_is_better:
            r = (1 / self.ci[1] if self.ci and self.ci[1] > 0 else 1 / self.ratio if self.ratio else math.inf)
            return r
        return self.ci[0] if self.ci else self.ratio


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def is_figure(path: tuple[str, ...]) -> bool:
    key = path[-1]
    parent = path[-2] if len(path) > 1 else ""
    if any(p in NEVER for p in path) or key == "n":
        return False
    if any(p.startswith("instructions") for p in path):
        return True
    if CONFIG.search(key):
        return False
    if UNIT.search(key) or (UNIT.search(parent) and key in STATS):
        return True
    return key in OUTCOMES or any(key.endswith(o) or key.startswith(o) for o in ("instructions", "overrun"))


def flatten(doc: Any, prefix: tuple[str, ...] = ()) -> dict[tuple[str, ...], float]:
    """Every finite numeric leaf by its key path (lists are skipped: they are samples or settings)."""
    out: dict[tuple[str, ...], float] = {}
    if isinstance(doc, dict):
        for k, v in doc.items():
            if _is_number(v):
                out[(*prefix, str(k))] = float(v)
            elif isinstance(v, dict):
                out.update(flatten(v, (*prefix, str(k))))
    return out


def samples_at(doc: Any, path: tuple[str, ...]) -> tuple[np.ndarray, str] | None:
    """Raw samples stored next to the figure at ``path`` (its parent dict's ``samples_<unit>``), with the unit."""
    node = doc
    for k in path[:-1]:
        if not isinstance(node, dict):
            return None
        node = node.get(k)
    if not isinstance(node, dict):
        return None
    for unit in UNIT_SCALE:
        values = node.get(f"samples_{unit}")
        if isinstance(values, list) and len(values) >= 10:
            return np.asarray(values, dtype=float), unit
    return None


def _stat(key: str, parent: str) -> tuple[float, str] | None:
    """(percentile or -1 for the mean, unit) of a figure key such as ``p99_us`` (or ``p99`` under ``x_us``)."""
    m = re.match(r"^(p\d+|median|max|mean)_(ns|us|ms|s)$", key)
    if m and m.group(1) in STATS:
        return STATS[m.group(1)], m.group(2)
    um = UNIT.search(parent)
    if key in STATS and um:
        return STATS[key], um.group(1)
    return None


def _apply(stat: float, x: np.ndarray) -> np.ndarray:
    return x.mean(axis=-1) if stat < 0 else np.percentile(x, stat, axis=-1)


def bootstrap_ratio(old: np.ndarray, new: np.ndarray, stat: float, n_boot: int = 1000, level: float = 0.95,
                    seed: int = 0) -> tuple[float, float]:
    """Percentile-bootstrap interval of stat(new) / stat(old), each sample set resampled independently."""
    rng = np.random.default_rng(seed)
    lo_q, hi_q = (1 - level) / 2 * 100, (1 + level) / 2 * 100
    ratios = np.empty(n_boot)
    chunk = max(1, 2_000_000 // max(len(old), len(new)))
    for start in range(0, n_boot, chunk):
        b = min(chunk, n_boot - start)
        so = _apply(stat, old[rng.integers(0, len(old), size=(b, len(old)))])
        sn = _apply(stat, new[rng.integers(0, len(new), size=(b, len(new)))])
        with np.errstate(divide="ignore", invalid="ignore"):
            ratios[start : start + b] = sn / so
    return float(np.percentile(ratios, lo_q)), float(np.percentile(ratios, hi_q))


def compare_docs(old: dict[str, Any], new: dict[str, Any], all_numbers: bool = False, n_boot: int = 1000,
                 prefix: str = "") -> list[Row]:
    """Rows for every figure present in both documents."""
    fo, fn = flatten(old), flatten(new)
    rows = []
    for path in fo:
        if path not in fn or not (all_numbers or is_figure(path)):
            continue
        row = Row(prefix + ".".join(path), fo[path], fn[path], higher_is_better=path[-1] in HIGHER_IS_BETTER)
        stat = _stat(path[-1], path[-2] if len(path) > 1 else "")
        so, sn = samples_at(old, path), samples_at(new, path)
        if stat is not None and so is not None and sn is not None:
            scale_o = UNIT_SCALE[so[1]] / UNIT_SCALE[stat[1]]
            scale_n = UNIT_SCALE[sn[1]] / UNIT_SCALE[stat[1]]
            row.ci = bootstrap_ratio(so[0] * scale_o, sn[0] * scale_n, stat[0], n_boot)
        rows.append(row)
    return rows


def load(path: Path) -> dict[str, dict[str, Any]]:
    """``{benchmark name: document}`` of a result file or a directory of them."""
    if path.is_dir():
        files = sorted(path.glob("*.json"))
        if not files:
            raise FileNotFoundError(f"{path}: no *.json benchmark results")
    elif path.is_file():
        files = [path]
    else:
        raise FileNotFoundError(f"{path}: no such file or directory")
    out = {}
    for f in files:
        try:
            doc = json.loads(f.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"{f}: not a JSON benchmark result ({exc})") from None
        if not isinstance(doc, dict):
            raise ValueError(f"{f}: not a JSON benchmark result (top level is not an object)")
        out[str(doc.get("benchmark", f.stem))] = doc
    return out


def compare_paths(old: Path, new: Path, all_numbers: bool = False, match: str | None = None,
                  n_boot: int = 1000) -> tuple[list[Row], list[str]]:
    """Rows of every benchmark present on both sides (prefixed ``<benchmark>:`` when comparing directories),
    and notes on benchmarks present on one side only."""
    a, b = load(old), load(new)
    single = len(a) == 1 and len(b) == 1
    rows: list[Row] = []
    notes = [f"{name}: only in {old}" for name in a if name not in b and not single]
    notes += [f"{name}: only in {new}" for name in b if name not in a and not single]
    pairs = [(next(iter(a)), next(iter(b)))] if single else [(n, n) for n in a if n in b]
    pattern = re.compile(match) if match else None
    for na, nb in pairs:
        prefix = "" if single else f"{na}:"
        for row in compare_docs(a[na], b[nb], all_numbers, n_boot, prefix):
            if pattern is None or pattern.search(row.figure):
                rows.append(row)
    for side, docs in (("old", a), ("new", b)):
        for name, doc in docs.items():
            commit = doc.get("machine", {}).get("commit") if isinstance(doc.get("machine"), dict) else None
            if commit and name in (a if side == "old" else b) and single:
                notes.append(f"{side}: {name} at {commit}, {doc['machine'].get('time_utc', '?')}")
    return rows, notes
