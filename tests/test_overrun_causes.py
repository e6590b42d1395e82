"""Overrun attribution from the controller's send stamp, and the per-hop trace of a real realtime run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.master.timing import ControllerTiming, overrun_cause
from cosim.sdk import trace
from tests.master_helpers import run, scenario

MS = 1_000_000


@pytest.mark.parametrize(("sent", "cause"), [
    (3 * MS, "delivery"),      # left 1 ms before the deadline, arrived after it: the bus / the master's CPU
    (4 * MS, "delivery"),      # exactly at the deadline still counts as in time
    (4 * MS + 1, "controller"),  # left after the deadline: the controller's own time
    (0, "unknown"),            # no stamp
    (-5 * MS, "unknown"),      # another host's clock ("sent" before the state was even published)
    (9 * MS, "unknown"),       # "sent" after it arrived: not our clock
])
def test_cause_follows_the_send_stamp(sent: int, cause: str) -> None:
    base = 1000 * MS  # the master's clock at the state's publication
    stamp = base + sent if sent else 0
    assert overrun_cause(stamp, published_ns=base, deadline_ns=base + 4 * MS, arrival_ns=base + 5 * MS) == cause


def test_unclassified_overruns_are_reported_as_no_command() -> None:
    t = ControllerTiming("c")
    t.overruns = 3
    t.causes["delivery"] = 1
    assert t.summary()["overrun_causes"] == {"controller": 0, "delivery": 1, "unknown": 0, "invalid": 0,
                                              "no_command": 2}


def test_trace_splits_every_tick_into_hops(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(trace.ENV, str(tmp_path / "trace"))
    sc = scenario([{"name": "pid", "module": "controllers.geometric", "active": True}], duration=1.0,
                  timing={"mode": "realtime"})
    manifest, _ = run(sc, tmp_path)
    assert manifest["status"] == "completed"
    h = trace.hops(tmp_path / "trace", "pid")
    assert len(h["tick"]) >= 240  # every answered tick of 250
    hops = list(trace.CHAIN)
    assert set(h) == {"tick", "total", "master_put", *hops}
    # The hops are consecutive stamps on one clock: each is >= 0 (up to the 1 µs rounding of solve_ms) and
    # they add up to the total from the schedule to the master's receipt.
    # A tick whose command missed the deadline has no receipt: NaN there, one per overrun the master counted.
    late = ~np.isfinite(h["total"])
    assert late.sum() <= manifest["timing"]["pid"]["overruns"]
    ok = ~late
    for k in [*hops, "master_put"]:
        assert (h[k][ok] > -1e-3).all(), k
    np.testing.assert_allclose(sum(h[k][ok] for k in hops), h["total"][ok], atol=2e-3)
    assert np.median(h["solve"]) < np.median(h["total"][ok])
    assert trace.main([str(tmp_path / "trace"), "pid"]) == 0
    assert trace.main([str(tmp_path / "missing"), "pid"]) == 2
