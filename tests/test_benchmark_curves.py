"""benchmarks/curves.py in quick mode: every curve is written, complete and plotted (no speed is asserted)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from benchmarks import curves
from benchmarks.common import RESULTS


def test_quick_curves_are_complete_finite_and_plotted() -> None:
    payload = curves.main(quick=True)
    path = RESULTS / "curves.json"
    assert path.exists()
    written = json.loads(path.read_text())
    assert written["quick"] is True
    assert set(written["curves"]) == {"nmpc_horizon", "gp_nmpc_support", "gp_nmpc_training_size",
                                      "identify_log_length", "master_standby"}
    assert written["curves"] == json.loads(json.dumps(payload["curves"]))
    for name, curve in written["curves"].items():
        xs = curve["x"]
        assert xs and curve["x_name"], name
        for key in ("p50_ms", "p99_ms"):
            ys = curve[key]
            assert len(ys) == len(xs), (name, key)
            assert all(math.isfinite(y) and y > 0 for y in ys), (name, key, ys)
        assert all(a <= b for a, b in zip(curve["p50_ms"], curve["p99_ms"])), name
        png = Path(written["plots"][name])
        assert png.exists() and png.stat().st_size > 0 and png.parent == RESULTS / "curves", name
