"""Error signals of a run and the statistics of the thesis's tables (A.3 / A.4 / 3.1, fig. 6.1, table A.1).

Pure functions on numpy arrays and the ticks DataFrame, so the tests can check them against known signals.
Errors are *true* state minus reference (the plant's truth, not the noisy measurement): position, ZYX Euler
attitude against (0, 0, ref_yaw), velocity, body rates against zero; thrust is each rotor's applied commanded
force ``f_i`` and the actual (lagged, saturated) force ``gamma_i``.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cosim.log.events import EventKind

Array = NDArray[np.float64]
#: group → axis label → samples: the unit every table, plot and test works on.
Signals = dict[str, dict[str, Array]]

#: Signal groups in table order, with their unit (for headers and axis labels).
GROUPS: dict[str, str] = {
    "position_error": "m",
    "orientation_error": "rad",
    "velocity_error": "m/s",
    "angular_velocity_error": "rad/s",
    "thrust": "N",
    "actual_thrust": "N",
}
TITLES: dict[str, str] = {
    "position_error": "Position error", "orientation_error": "Orientation error",
    "velocity_error": "Linear velocity error", "angular_velocity_error": "Angular velocity error",
    "thrust": "Thrust (commanded f)", "actual_thrust": "Thrust (actual γ)",
}
REQUIRED_COLUMNS = ("t", *(f"true_p{a}" for a in "xyz"), *(f"true_q{a}" for a in "wxyz"),
                    *(f"true_v{a}" for a in "xyz"), *(f"true_w{a}" for a in "xyz"),
                    *(f"ref_p{a}" for a in "xyz"), "ref_yaw")


def wrap_angle(a: ArrayLike) -> Array:
    """Map angles to [−π, π), so a yaw error across ±π is small rather than ~2π."""
    return np.asarray((np.asarray(a) + np.pi) % (2 * np.pi) - np.pi, dtype=np.float64)


def quat_to_euler_zyx(qw: ArrayLike, qx: ArrayLike, qy: ArrayLike, qz: ArrayLike) -> tuple[Array, Array, Array]:
    """(roll φ, pitch θ, yaw ψ) with R = Rz(ψ) Ry(θ) Rx(φ) for a Hamilton body→world quaternion (DESIGN §2).

    The quaternion is normalised first (logged values carry rounding); pitch is clipped at ±π/2.
    """
    q = np.stack([np.asarray(v, dtype=np.float64) for v in (qw, qx, qy, qz)])
    w, x, y, z = q / np.linalg.norm(q, axis=0)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def rotor_columns(columns: list[str], prefix: str) -> list[str]:
    """``f1 … fn`` (or ``gamma1 …``) in rotor order; per-controller proposals (``pid__f1``) are excluded."""
    found = [(int(m.group(1)), c) for c in columns if (m := re.fullmatch(rf"{prefix}(\d+)", c))]
    return [c for _, c in sorted(found)]


def missing_columns(columns: list[str]) -> list[str]:
    """Columns the analysis needs that a ticks table lacks (empty when it is a usable run log)."""
    have = set(columns)
    missing = [c for c in REQUIRED_COLUMNS if c not in have]
    if not rotor_columns(columns, "f"):
        missing.append("f1…fn")
    return missing


def after_skip(ticks: Any, skip_s: float) -> Any:
    """The rows at least ``skip_s`` after the first tick (the settling transient is excluded)."""
    t = ticks["t"].to_numpy(dtype=float)
    if t.size == 0:
        return ticks
    return ticks[t - t[0] >= skip_s - 1e-9]


def skip_mask(t: Array, skip_s: float) -> NDArray[np.bool_]:
    """:func:`after_skip` as a row mask over the time column alone (a long run's table is never filtered whole)."""
    t = np.asarray(t, dtype=float)
    return t - t[0] >= skip_s - 1e-9 if t.size else np.zeros(0, dtype=bool)


def signal_groups(columns: Sequence[str]) -> list[str]:
    """The groups a log with these columns has, in table order (``actual_thrust`` needs ``gamma1 …``)."""
    return [g for g in GROUPS if g != "actual_thrust" or rotor_columns(list(columns), "gamma")]


def group_columns(group: str, columns: Sequence[str]) -> list[str]:
    """The tick columns one signal group is computed from, so a statistic reads just those."""
    cols = list(columns)
    if group == "position_error":
        return [f"{w}_p{a}" for a in "xyz" for w in ("true", "ref")]
    if group == "orientation_error":
        return ["true_qw", "true_qx", "true_qy", "true_qz", "ref_yaw"]
    if group == "velocity_error":
        return [f"true_v{a}" for a in "xyz"] + [f"ref_v{a}" for a in "xyz" if f"ref_v{a}" in cols]
    if group == "angular_velocity_error":
        return [f"true_w{a}" for a in "xyz"]
    return rotor_columns(cols, "f" if group == "thrust" else "gamma")


def group_signals(group: str, col: dict[str, Array], n: int) -> dict[str, Array]:
    """One group's axis → samples from its columns (:func:`group_columns`) as float arrays of ``n`` rows."""
    if group == "position_error":
        return {a: col[f"true_p{a}"] - col[f"ref_p{a}"] for a in "xyz"}
    if group == "orientation_error":
        roll, pitch, yaw = quat_to_euler_zyx(col["true_qw"], col["true_qx"], col["true_qy"], col["true_qz"])
        return {"x": roll, "y": pitch, "z": wrap_angle(yaw - col["ref_yaw"])}
    if group == "velocity_error":
        zero = np.zeros(n)
        return {a: col[f"true_v{a}"] - col.get(f"ref_v{a}", zero) for a in "xyz"}
    if group == "angular_velocity_error":
        return {a: col[f"true_w{a}"] for a in "xyz"}
    return {c: col[c] for c in rotor_columns(list(col), "f" if group == "thrust" else "gamma")}


def error_signals(ticks: Any) -> Signals:
    """The report's signal groups from a ticks DataFrame (see the module docstring for the definitions)."""
    col = {c: ticks[c].to_numpy(dtype=float) for c in ticks.columns if ticks[c].dtype.kind in "fiub"}
    return {g: group_signals(g, col, len(ticks)) for g in signal_groups(list(ticks.columns))}


def source_signals(src: Any, group: str, keep: NDArray[np.bool_]) -> dict[str, Array]:
    """One group's signals over the rows ``keep`` selects, from a :class:`~cosim.log.streaming.TickSource`:
    only that group's columns are read (the same floats :func:`error_signals` takes from a DataFrame)."""
    cols = src.read(group_columns(group, src.columns))
    col = {c: np.asarray(v, dtype=float)[keep] for c, v in cols.items()}
    return group_signals(group, col, int(np.count_nonzero(keep)))


def minmax_indices(y: Array, buckets: NDArray[np.intp]) -> NDArray[np.intp]:
    """Indices into ``y`` that keep, of each run of equal ``buckets`` labels (non-decreasing, e.g. a pixel
    column), its smallest and its largest sample, in order: a line drawn through them covers the same pixels
    as one through every sample, so a one-sample spike is never dropped (a stride would miss it). NaN is kept
    only where a bucket has nothing else (a gap in the line)."""
    y = np.asarray(y, dtype=float)
    if y.size == 0:
        return np.zeros(0, dtype=np.intp)
    first = np.r_[0, np.flatnonzero(np.diff(buckets)) + 1]
    last = np.r_[first[1:] - 1, y.size - 1]
    nan = np.isnan(y)
    low = np.lexsort((np.where(nan, np.inf, y), buckets))[first]
    high = np.lexsort((np.where(nan, -np.inf, y), buckets))[last]
    return np.unique(np.concatenate([low, high]))


def pixel_buckets(n: int, pixels: int) -> NDArray[np.intp]:
    """Labels of ``n`` evenly spaced samples in ``pixels`` equal buckets (the identity when they fit)."""
    return np.arange(n) if n <= 2 * pixels else (np.arange(n) * pixels) // n


def sampling_rate(t: Array) -> float:
    """Samples per second from the median time step (robust to a dropped or duplicated row)."""
    dt = np.diff(np.asarray(t, dtype=float))
    dt = dt[dt > 0]
    return float(1.0 / np.median(dt)) if dt.size else float("nan")


def describe(x: Array) -> dict[str, float]:
    """Median, mean, IQR (p75 − p25) and range (max − min): the columns of tables 3.1 / A.3 / A.4."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {k: float("nan") for k in ("median", "mean", "iqr", "range", "p25", "p75", "min", "max", "std")}
    p25, p50, p75 = np.percentile(x, [25, 50, 75])
    return {"median": float(p50), "mean": float(np.mean(x)), "iqr": float(p75 - p25),
            "range": float(np.max(x) - np.min(x)), "p25": float(p25), "p75": float(p75),
            "min": float(np.min(x)), "max": float(np.max(x)), "std": float(np.std(x))}


def describe_signals(signals: Signals) -> dict[str, dict[str, dict[str, float]]]:
    return {g: {a: describe(x) for a, x in axes.items()} for g, axes in signals.items()}


def solve_time_stats(solve_ms: Array, deadline_ms: float) -> dict[str, float]:
    """Percentiles of solve time and the fraction of ticks whose solve alone exceeded the deadline (fig. 6.1).

    Solve time excludes transport; a tick can still overrun with a fast solve (see the overrun statistics).
    """
    x = np.asarray(solve_ms, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"n": 0, "mean": float("nan"), "p50": float("nan"), "p90": float("nan"), "p99": float("nan"),
                "max": float("nan"), "above_deadline_fraction": float("nan"), "deadline_ms": deadline_ms}
    p50, p90, p99 = np.percentile(x, [50, 90, 99])
    return {"n": int(x.size), "mean": float(np.mean(x)), "p50": float(p50), "p90": float(p90), "p99": float(p99),
            "max": float(np.max(x)), "above_deadline_fraction": float(np.mean(x > deadline_ms)),
            "deadline_ms": deadline_ms}


def mann_whitney(a: Array, b: Array, alpha: float = 0.05) -> dict[str, Any]:
    """Two-sided Mann–Whitney U test (table A.1): do the two samples come from the same distribution?

    Note that tick samples are autocorrelated, so p-values are optimistic (as in the thesis's own use).
    """
    from scipy.stats import mannwhitneyu

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if a.size == 0 or b.size == 0:
        return {"U": float("nan"), "p": float("nan"), "significant": False, "n_a": int(a.size), "n_b": int(b.size)}
    res = mannwhitneyu(a, b, alternative="two-sided")
    p = float(res.pvalue)
    return {"U": float(res.statistic), "p": p, "significant": bool(p < alpha), "n_a": int(a.size),
            "n_b": int(b.size)}


def spread_test(a: Array, b: Array, alpha: float = 0.05) -> dict[str, Any]:
    """Mann–Whitney U on each sample's absolute deviation from its own median: a rank test of *spread*.

    The plain U test compares location, so two zero-centred errors of very different size (a quiet and a
    turbulent hover) pass it; the thesis's finding is the larger spread, which this test detects.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if a.size == 0 or b.size == 0:
        return mann_whitney(a, b, alpha)
    return mann_whitney(np.abs(a - np.median(a)), np.abs(b - np.median(b)), alpha)


def overrun_summary(manifest: dict[str, Any], events: list[dict[str, Any]],
                    held_out: dict[str, int] | None = None) -> dict[str, Any]:
    """Deadline accounting from the manifest's ``timing`` and events.jsonl (whole run, settling included).
    ``held_out``: per kind, the events counted but not kept in ``events`` (a long run's per-tick overruns)."""
    kinds: dict[str, int] = dict(held_out or {})
    for ev in events:
        kinds[str(ev.get("event"))] = kinds.get(str(ev.get("event")), 0) + 1
    swaps = [ev for ev in events if ev.get("event") == EventKind.SWAP]
    late = [ev for ev in events if ev.get("event") == EventKind.LATE_COMMAND]
    per_controller = {name: {k: t.get(k) for k in ("overruns", "missed_cycles", "late", "invalid", "proposals",
                                                     "last_overrun_tick", "overrun_causes")}
                      for name, t in (manifest.get("timing") or {}).items()}
    return {
        "overrun_events": kinds.get(EventKind.OVERRUN, 0),
        "late_commands": len(late),
        "missed_cycles_events": int(sum(int(ev.get("missed_cycles", 0) or 0) for ev in late)),
        "missed_cycles": int(sum(int(t.get("missed_cycles") or 0) for t in per_controller.values())),
        "swaps": len(swaps),
        "failovers": sum(1 for ev in swaps if ev.get("source") == "failover"),
        "controller_lost": kinds.get(EventKind.CONTROLLER_LOST, 0),
        "controller_unresponsive": kinds.get(EventKind.CONTROLLER_UNRESPONSIVE, 0),
        "invalid_commands": kinds.get(EventKind.INVALID_COMMAND, 0),
        "master_lag": kinds.get(EventKind.MASTER_LAG, 0),
        "per_controller": per_controller,
    }
