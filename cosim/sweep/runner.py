"""One variant, self-contained: its own run id, its own free loopback port and key namespace, its own run log.

:func:`run_variant` is what every engine executes (in a pool process or a Ray worker). It never raises: a run
that fails, for whatever reason, comes back as a row with ``status = "failed"`` and the error, so one bad
variant cannot stop a sweep.
"""

from __future__ import annotations

import json
import math
import platform
import shutil
import time
import traceback
from pathlib import Path
from typing import Any

from cosim.sweep.variants import Variant

#: The one status that counts as finished (a resumed sweep skips these variants).
COMPLETED = "completed"
#: How much of an error message a row keeps.
MAX_ERROR_CHARS = 4000
AXES = "xyz"
#: Set in a worker process once a run there was interrupted (SIGTERM from the driver): the variants it was
#: already handed are then returned unflown, so an interrupted sweep stops at once.
_interrupted = False
STATS = ("median_mm", "iqr_mm", "rms_mm", "max_abs_mm")


def identity(variant: Variant) -> dict[str, Any]:
    """The columns that say which variant a row is (also in rows of runs that never started)."""
    return {"index": variant.index, "key": variant.key, "run_id": variant.run_id, "controller": variant.controller,
            "module": variant.module, "controller_params": json.dumps(variant.controller_params, sort_keys=True),
            "seed": variant.seed, "params": variant.params}


def failed_row(variant: Variant, error: str, status: str = "failed") -> dict[str, Any]:
    return {**identity(variant), "status": status, "error": error[:MAX_ERROR_CHARS], "host": platform.node()}


def metrics(run_dir: Path, manifest: dict[str, Any], settle: float) -> dict[str, Any]:
    """Tracking error after ``settle`` (true − reference, mm, per axis and |e|) and timing from the manifest."""
    from cosim.master.summary import tracking_error

    out: dict[str, Any] = {"status": manifest["status"], "mode": manifest["mode"], "ticks": manifest["ticks"],
                           "sim_time_s": manifest["sim_time_s"], "wall_time_s": manifest["wall_time_s"],
                           "real_time_factor": manifest["real_time_factor"],
                           "stop_reason": manifest.get("stop_reason")}
    if manifest["ticks"]:
        errors = tracking_error(run_dir, skip_s=settle)
        for axis in AXES:
            for stat in STATS:
                out[f"e_{axis}_{stat}"] = errors[axis][stat]
        out["e_rms_mm"] = math.sqrt(sum(errors[a]["rms_mm"] ** 2 for a in AXES))  # RMS of |e|
        out["e_iqr_max_mm"] = max(errors[a]["iqr_mm"] for a in AXES)
    timing: dict[str, dict[str, Any]] = manifest.get("timing", {})
    active = manifest["controllers"]["active"]
    t = timing.get(active, {})
    for src, dst in (("p50_ms", "solve_p50_ms"), ("p99_ms", "solve_p99_ms"), ("max_ms", "solve_max_ms"),
                     ("latency_p50_ms", "latency_p50_ms"), ("latency_p99_ms", "latency_p99_ms")):
        out[dst] = t.get(src)
    for what in ("overruns", "missed_cycles", "invalid", "late"):
        out[what] = int(sum(c.get(what, 0) for c in timing.values()))
    out["timing_json"] = json.dumps(timing, sort_keys=True)
    return out


def run_variant(variant: Variant, out_dir: str) -> dict[str, Any]:
    """Fly one variant into ``<out_dir>/runs/<run_id>/`` and return its row (never raises, see the module doc)."""
    global _interrupted
    if _interrupted:
        return failed_row(variant, "not run: the sweep was interrupted", status="interrupted")
    start = time.perf_counter()
    row = {**identity(variant), "host": platform.node()}
    try:
        from cosim.master.loop import Master, RunError, RunOptions
        from cosim.scenario.loading import scenario_from_dict

        runs = Path(out_dir) / "runs"
        run_dir = runs / variant.run_id
        if run_dir.exists():  # an earlier attempt that failed or was killed: this one starts afresh
            shutil.rmtree(run_dir)
        scenario = scenario_from_dict(variant.data, base_dir=variant.base_dir)
        # listen=None: the master picks a free loopback port; the run id is the key namespace on the bus.
        master = Master(scenario, RunOptions(runs_dir=runs, run_id=variant.run_id, listen=None))
        try:
            manifest = master.run()
        except RunError as exc:
            row.update(status="failed", error=str(exc)[:MAX_ERROR_CHARS])
        else:
            _interrupted = manifest["status"] == "interrupted"
            row.update(metrics(master.run_dir, manifest, variant.settle))
            row["error"] = None if manifest["status"] == COMPLETED else f"run {manifest['status']}"
    except Exception as exc:  # isolate the variant whatever went wrong
        tb = traceback.format_exception_only(type(exc), exc)
        row.update(status="failed", error="".join(tb).strip()[:MAX_ERROR_CHARS])
    row["job_s"] = time.perf_counter() - start
    return row
