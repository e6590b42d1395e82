"""Per-tick timestamps of the realtime chain (master publish → controller wake → solve → master receipt).

An overrun with a normal ``solve_ms`` says only that time was lost *somewhere* outside the solver. With
``COSIM_TRACE_DIR=DIR`` set, the master and every controller process write one ``<who>.npy`` table of
``perf_counter_ns`` stamps (CLOCK_MONOTONIC: one clock for all processes on the machine) per tick, so each late
tick can be split into its hops (`python -m cosim.sdk.trace DIR`). Off by default: one ``is None`` check per
tick; on, one row write into a preallocated array.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

ENV = "COSIM_TRACE_DIR"

#: Columns of each table (ns on the shared monotonic clock; tick as an integer).
MASTER_COLUMNS = ("tick", "scheduled", "publish", "published", "arrival")
CONTROLLER_COLUMNS = ("tick", "received", "dequeued", "step_start", "step_end", "sent")


class TickTrace:
    """Preallocated rows of int64 stamps, saved once at the end (never during the loop)."""

    def __init__(self, path: Path, columns: tuple[str, ...], rows: int = 1 << 20) -> None:
        self.path, self.columns = path, columns
        self.data = np.zeros((rows, len(columns)), dtype=np.int64)
        self.n = 0

    @classmethod
    def from_env(cls, who: str, columns: tuple[str, ...]) -> TickTrace | None:
        """A trace writing ``$COSIM_TRACE_DIR/<who>.npy``, or None when the variable is unset."""
        folder = os.environ.get(ENV)
        if not folder:
            return None
        return cls(Path(folder) / f"{who}.npy", columns)

    def record(self, *stamps: int) -> None:
        if self.n < len(self.data):
            self.data[self.n] = stamps
            self.n += 1

    def save(self) -> Path:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        np.save(self.path, self.data[: self.n])
        return self.path


#: The hops that follow one another from the schedule to the master's receipt (they add up to ``total``);
#: ``master_put`` (the master's publish call) overlaps ``to_controller``, which starts when the call does.
CHAIN = ("master_wake", "to_controller", "controller_wake", "before_step", "solve", "controller_put", "to_master")


def hops(folder: Path, controller: str) -> dict[str, np.ndarray]:
    """Per tick answered by ``controller``: the time (ms) spent in each hop of the chain (see CHAIN)."""
    master = np.load(folder / "master.npy")
    ctrl = np.load(folder / f"{controller}.npy")
    m = {c: master[:, i] for i, c in enumerate(MASTER_COLUMNS)}
    c = {name: ctrl[:, i] for i, name in enumerate(CONTROLLER_COLUMNS)}
    ticks, im, ic = np.intersect1d(m["tick"], c["tick"], return_indices=True)
    ms = 1e-6
    # arrival 0: no command by the deadline (an overrun); its receipt hops are NaN, not a huge negative
    arrival = np.where(m["arrival"][im] > 0, m["arrival"][im], np.nan)
    return {
        "tick": ticks,
        "master_wake": (m["publish"][im] - m["scheduled"][im]) * ms,
        "master_put": (m["published"][im] - m["publish"][im]) * ms,
        "to_controller": (c["received"][ic] - m["publish"][im]) * ms,
        "controller_wake": (c["dequeued"][ic] - c["received"][ic]) * ms,
        "before_step": (c["step_start"][ic] - c["dequeued"][ic]) * ms,
        "solve": (c["step_end"][ic] - c["step_start"][ic]) * ms,
        "controller_put": (c["sent"][ic] - c["step_end"][ic]) * ms,
        "to_master": (arrival - c["sent"][ic]) * ms,
        "total": (arrival - m["scheduled"][im]) * ms,
    }


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) not in (2, 3):
        print("usage: python -m cosim.sdk.trace TRACE_DIR CONTROLLER [THRESHOLD_MS]", file=sys.stderr)
        return 2
    folder, name = Path(args[0]), args[1]
    threshold = float(args[2]) if len(args) == 3 else 2.0
    try:
        h = hops(folder, name)
    except (OSError, ValueError) as err:
        print(f"error: {folder}: {err}", file=sys.stderr)
        return 2
    names = [k for k in h if k != "tick"]
    print("hop               p50 ms   p99 ms   max ms")
    for k in names:
        v = h[k][np.isfinite(h[k])]
        print(f"{k:16s} {np.median(v):8.3f} {np.percentile(v, 99):8.3f} {v.max():8.3f}")
    slow = np.flatnonzero(~(h["total"] <= threshold))  # NaN: no command by the deadline
    print(f"\n{len(slow)} ticks with total > {threshold} ms or no command by the deadline:")
    print("tick    " + " ".join(f"{k[:10]:>10s}" for k in names))
    for i in slow[:60]:
        print(f"{h['tick'][i]:<7d} " + " ".join(f"{h[k][i]:10.3f}" for k in names))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
