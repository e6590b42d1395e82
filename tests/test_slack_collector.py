"""The slack collector: no automatic collection inside, CPython's generational schedule when asked."""

from __future__ import annotations

import gc

from cosim.sdk.collector import SlackCollector


class _Cycle:
    def __init__(self) -> None:
        self.me = self


def test_no_automatic_collection_inside_and_the_schedule_when_asked() -> None:
    assert gc.isenabled()
    with SlackCollector() as c:
        assert not gc.isenabled()
        gc.collect()
        for _ in range(5 * c.threshold0):  # cycles only a collection can free: automatic GC would have run
            _Cycle()
        assert gc.get_count()[0] >= 5 * c.threshold0
        c.collect()
        assert c.collections == [1, 0, 0] and gc.get_count()[0] < c.threshold0
        c.collect()  # nothing due: nothing done
        assert c.collections == [1, 0, 0]
        for _ in range(c.threshold1 * c.threshold2 - 1):
            for _ in range(c.threshold0):
                _Cycle()
            c.collect()
        # 100 due collections: every 10th of generation 1, the 100th a full one (CPython's 700 / 10 / 10)
        assert c.collections == [90, 9, 1]
    assert gc.isenabled()
