"""The memory benchmark in CI: peak RSS of a 600 s lockstep ``cosim run`` within 10 % of a 60 s
run's, for the master and for the whole process with its end-of-run story (benchmarks/memory.py, real processes:
the master and two geometric controllers over Zenoh; about two minutes on a quiet 2-core machine)."""

from __future__ import annotations

from benchmarks import memory


def test_peak_rss_of_a_600_s_run_stays_within_10_percent_of_a_60_s_run() -> None:
    result = memory.main()
    short, long = result["runs"]
    assert (short["duration_s"], long["duration_s"]) == (60.0, 600.0)
    assert short["status"] == long["status"] == "completed"
    assert long["ticks"] == 10 * short["ticks"]
    assert result["peak_ratio"] <= 1.10, result  # the master
    assert result["process_peak_ratio"] <= 1.10, result  # the whole cosim run process, story included
