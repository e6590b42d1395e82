"""The one tracking-error function (true position minus reference) and its end-of-run summary, shared by the
CLI, sweeps, identify, benchmarks and tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

_TRACKING_COLUMNS = ["t", *(f"{w}_p{a}" for w in ("true", "ref") for a in "xyz")]


def position_error_mm(ticks: pd.DataFrame, skip_s: float = 0.0) -> np.ndarray:
    """(n, 3) true position minus reference, mm, for the ticks at t ≥ ``skip_s``."""
    keep = (ticks["t"] >= skip_s).to_numpy()  # column by column, not a filtered copy of the frame (long runs)
    return np.column_stack([(ticks[f"true_p{a}"].to_numpy(dtype=float) - ticks[f"ref_p{a}"].to_numpy(dtype=float))[keep]
                            for a in "xyz"]) * 1e3


def tracking_error(run: Path | str | pd.DataFrame, skip_s: float = 1.0) -> dict[str, dict[str, float]]:
    """Median, IQR, RMS and max |e| (mm) per axis after ``skip_s`` of settling (all ticks if the run is shorter);
    ``run`` is a run directory or its ticks. Streamed (:mod:`cosim.log.streaming`; the percentiles exact), so the
    summary of a long run holds none of its columns (issue 16)."""
    from cosim.log import streaming as st

    src = st.as_source(run) if isinstance(run, pd.DataFrame) else st.TickSource(Path(run), columns=_TRACKING_COLUMNS)
    skip = skip_s if any(bool((b.cols["t"] >= skip_s).any()) for b in src.batches(["t"])) else -np.inf

    def values(a: str) -> st.Values:  # position_error_mm's definition, batch by batch
        return lambda b: ((b.cols[f"true_p{a}"].astype(float) - b.cols[f"ref_p{a}"].astype(float))
                          [b.cols["t"] >= skip] * 1e3)

    def ranks(n: int) -> list[int]:
        return [*st.median_ranks(n), *st.percentile_ranks(n, 75)[0], *st.percentile_ranks(n, 25)[0]]

    found, stats = st.order_statistics(src, _TRACKING_COLUMNS, [values(a) for a in "xyz"], ranks)
    out = {}
    for axis, v, s in zip("xyz", found, stats, strict=True):
        p75, p25 = (st.percentile_of(v[k:k + 2], st.percentile_ranks(s.n, q)[1]) for k, q in ((2, 75), (4, 25)))
        out[axis] = {"median_mm": st.median_of(v[:2]), "iqr_mm": p75 - p25, "rms_mm": float(np.sqrt(s.sumsq / s.n)),
                     "max_abs_mm": s.absmax}
    return out
