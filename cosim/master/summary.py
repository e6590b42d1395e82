"""The end-of-run summary: tracking error per axis and each controller's timing, from the run's own files."""

from __future__ import annotations

from typing import Any

import numpy as np

from cosim.master.recorder import load_ticks


def tracking_error(run_dir: Any, skip_s: float = 1.0) -> dict[str, dict[str, float]]:
    """Median, IQR, RMS and max |e| (mm) of true position minus reference, after ``skip_s`` of settling."""
    ticks = load_ticks(run_dir)
    ticks = ticks[ticks["t"] >= skip_s] if (ticks["t"] >= skip_s).any() else ticks
    out = {}
    for axis in "xyz":
        e = (ticks[f"true_p{axis}"] - ticks[f"ref_p{axis}"]).to_numpy() * 1e3
        out[axis] = {"median_mm": float(np.median(e)), "iqr_mm": float(np.subtract(*np.percentile(e, [75, 25]))),
                     "rms_mm": float(np.sqrt(np.mean(e**2))), "max_abs_mm": float(np.max(np.abs(e)))}
    return out
