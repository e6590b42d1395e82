"""The one tracking-error function (true position minus reference) and its end-of-run summary, shared by the
CLI, sweeps, identify, benchmarks and tests."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

if TYPE_CHECKING:
    from cosim.log.streaming import TickSource

_TRACKING_COLUMNS = ["t", *(f"{w}_p{a}" for w in ("true", "ref") for a in "xyz")]


def position_error_mm(ticks: pd.DataFrame, skip_s: float = 0.0) -> np.ndarray:
    """(n, 3) true position minus reference, mm, for the ticks at t ≥ ``skip_s`` (:func:`axis_error_mm` per axis:
    column by column, not a filtered copy of the frame)."""
    from cosim.log.streaming import as_source

    src = as_source(ticks)
    keep = src.column("t") >= skip_s
    return np.column_stack([axis_error_mm(src, a)[keep] for a in "xyz"])


def axis_error_mm(src: TickSource, axis: str) -> np.ndarray:
    """True minus reference position along ``axis``, mm, every tick: the one definition of the tracking error, on
    just the two columns it needs, read whole (a long run's other columns are not loaded)."""
    cols = src.read([f"true_p{axis}", f"ref_p{axis}"])
    e = cols.pop(f"true_p{axis}").astype(float, copy=False) - cols.pop(f"ref_p{axis}").astype(float, copy=False)
    e *= 1e3  # in place: one array of the run's length less at the peak, the same floats
    return e


def tracking_error(run: Path | str | pd.DataFrame, skip_s: float = 1.0) -> dict[str, dict[str, float]]:
    """Median, IQR, RMS and max |e| (mm) per axis after ``skip_s`` of settling (all ticks if the run is shorter);
    ``run`` is a run directory or its ticks. From a directory only ``t`` and one axis's two columns are held
    at a time, so the summary of a long run costs little memory."""
    from cosim.log.streaming import TickSource, as_source

    src = as_source(run) if isinstance(run, pd.DataFrame) else TickSource(Path(run), columns=_TRACKING_COLUMNS)
    t = src.column("t")
    keep = t >= (skip_s if (t >= skip_s).any() else -np.inf)
    out = {}
    for axis in "xyz":
        e = axis_error_mm(src, axis)[keep]
        p75, p25 = np.percentile(e, [75, 25])
        out[axis] = {"median_mm": float(np.median(e)), "iqr_mm": float(p75 - p25),
                     "rms_mm": float(np.sqrt(np.mean(e**2))), "max_abs_mm": float(np.max(np.abs(e)))}
    return out
