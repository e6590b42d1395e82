"""The one tracking-error function (true position minus reference) and its end-of-run summary, shared by the
CLI, sweeps, identify, benchmarks and tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from cosim.master.recorder import load_ticks

_TRACKING_COLUMNS = ["t", *(f"{w}_p{a}" for w in ("true", "ref") for a in "xyz")]


def position_error_mm(ticks: pd.DataFrame, skip_s: float = 0.0) -> np.ndarray:
    """(n, 3) true position minus reference, mm, for the ticks at t ≥ ``skip_s``."""
    keep = (ticks["t"] >= skip_s).to_numpy()  # column by column, not a filtered copy of the frame (long runs)
    return np.column_stack([(ticks[f"true_p{a}"].to_numpy(dtype=float) - ticks[f"ref_p{a}"].to_numpy(dtype=float))[keep]
                            for a in "xyz"]) * 1e3


def tracking_error(run: Path | str | pd.DataFrame, skip_s: float = 1.0) -> dict[str, dict[str, float]]:
    """Median, IQR, RMS and max |e| (mm) per axis after ``skip_s`` of settling (all ticks if the run is shorter);
    ``run`` is a run directory or its ticks."""
    ticks = run if isinstance(run, pd.DataFrame) else load_ticks(Path(run), columns=_TRACKING_COLUMNS)
    e = position_error_mm(ticks, skip_s if (ticks["t"] >= skip_s).any() else -np.inf)
    out = {}
    for i, axis in enumerate("xyz"):
        a = e[:, i]
        out[axis] = {"median_mm": float(np.median(a)), "iqr_mm": float(np.subtract(*np.percentile(a, [75, 25]))),
                     "rms_mm": float(np.sqrt(np.mean(a**2))), "max_abs_mm": float(np.max(np.abs(a)))}
    return out
