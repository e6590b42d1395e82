"""Run every benchmark (`make bench`); each writes benchmarks/results/<name>.json, then one line with the
headline figures is appended to benchmarks/history.jsonl (`cosim bench history` prints it)."""

from __future__ import annotations

from benchmarks import (
    bus_roundtrip,
    curves,
    fleet,
    fmu_tick,
    identify,
    identify_ulog,
    master,
    mcap,
    memory,
    nmpc,
    nmpc_blasfeo,
    nmpc_blasfeo_gp,
    nmpc_shadow,
    report_memory,
    sweep,
    thesis_pair_builds,
    viewing,
)
from benchmarks.common import stats_with_samples, write_result


def main() -> None:
    fmu_tick.main()
    bus_roundtrip.main()
    master.main()
    fleet.main()
    thesis_pair_builds.main()
    memory.main()
    mcap.main()
    report_memory.main()
    nmpc.main()
    nmpc_shadow.main()
    nmpc_blasfeo.main()
    nmpc_blasfeo_gp.main()
    viewing.main()
    identify.main()
    identify_ulog.main()
    sweep.main()
    curves.main()
    timing()
    history()


def timing() -> None:
    """The timing-budget figures (cosim/timing), with raw samples -> benchmarks/results/timing.json."""
    from cosim.timing import benchmark

    benchmark.main(write_result, stats_with_samples)


def history() -> None:
    """Append this run's headline figures to benchmarks/history.jsonl (append-only)."""
    from cosim.timing.history import HISTORY, append_history

    line = append_history()
    print(f"history: {len(line['figures'])} headline figures at {line['commit'][:12]} -> {HISTORY}")


if __name__ == "__main__":
    main()
