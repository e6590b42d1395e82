"""Python's cyclic garbage collector, run in a loop's slack instead of wherever an allocation trips it.

CPython starts a collection inside whichever thread allocates past the threshold — on a realtime master that
was a Zenoh callback thread, which then delivered a command 0.3–3.8 ms late (measured: the same tick, ≈ 85,
every run; an overrun in 2 of 5 one-minute runs). With this, automatic collection is off for the loop and
:meth:`SlackCollector.collect` runs the same generational schedule at a point the loop chooses (after its
answer is out). Objects that live for the whole run should be ``gc.freeze()``-d first, so a full pass only
walks what the loop itself created.
"""

from __future__ import annotations

import gc
from types import TracebackType


class SlackCollector:
    """Context manager: automatic GC off inside, ``collect()`` keeps CPython's thresholds (700 / 10 / 10)."""

    def __init__(self) -> None:
        self.threshold0, self.threshold1, self.threshold2 = gc.get_threshold()
        self.young = self.middle = 0  # collections of generation 0 / 1 since the last older one
        self.was_enabled = True
        self.collections = [0, 0, 0]

    def __enter__(self) -> SlackCollector:
        self.was_enabled = gc.isenabled()
        gc.disable()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self.was_enabled:
            gc.enable()

    def collect(self) -> None:
        """Collect what is due (usually nothing: one counter read)."""
        if gc.get_count()[0] < self.threshold0:
            return
        generation = 0
        self.young += 1
        if self.young >= self.threshold1:
            self.young, generation = 0, 1
            self.middle += 1
            if self.middle >= self.threshold2:
                self.middle, generation = 0, 2
        gc.collect(generation)
        self.collections[generation] += 1
