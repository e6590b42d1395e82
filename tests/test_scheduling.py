"""Realtime runs put the master and its controllers under SCHED_FIFO where permitted (cosim/scheduling.py): every
thread of a process, the active controller above the standbys and alone on the last CPU, re-ranked on a swap,
and lockstep left alone."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.master_helpers import run, scenario

PROBE = textwrap.dedent("""
    import _thread, ctypes, os, threading, time
    from cosim.scheduling import set_process_priority
    stop = threading.Event()
    python_thread = threading.Thread(target=stop.wait)  # any other thread (a Python helper): 5 below
    python_thread.start()
    foreign = []

    def zenoh_like():  # named like a Zenoh runtime thread: raised with the caller
        ctypes.CDLL(None).prctl(15, b"rx-probe", 0, 0, 0)  # PR_SET_NAME
        foreign.append(threading.get_native_id())
        stop.wait()

    _thread.start_new_thread(zenoh_like, ())
    while not foreign:
        time.sleep(0.001)
    applied = set_process_priority(20)
    policy = lambda tid: os.sched_getscheduler(tid)
    raised = [policy(t) == os.SCHED_FIFO for t in (threading.get_native_id(), foreign[0])]
    helper = python_thread.native_id
    kept = policy(helper) == os.SCHED_FIFO and os.sched_getparam(helper).sched_priority == 15
    back = set_process_priority(None)
    other = all(policy(t) == os.SCHED_OTHER for t in (threading.get_native_id(), foreign[0], helper))
    stop.set()
    print(applied, "|", all(raised), kept, "|", back, other)
""")


def _fifo_permitted() -> bool:
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True, check=False).returncode == 0


def test_priority_raises_caller_and_foreign_threads_python_helpers_a_bit_less_and_drops_again() -> None:
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[1]).stdout.strip()
    if not _fifo_permitted():
        assert out.startswith("normal (SCHED_FIFO not permitted"), out
        return
    applied, threads, restored = (part.strip() for part in out.split("|"))
    assert applied == "SCHED_FIFO 20"
    assert threads == "True True"  # main and foreign threads at 20, the Python background thread at 15
    assert restored == "normal True"


@pytest.mark.skipif(not _fifo_permitted(), reason="SCHED_FIFO needs CAP_SYS_NICE on this machine")
def test_realtime_run_ranks_master_active_and_standby_and_re_ranks_on_swap(tmp_path: Path) -> None:
    two: list[dict[str, Any]] = [{"name": "pid", "module": "controllers.geometric", "active": True},
           {"name": "stiff", "module": "controllers.geometric"}]
    sc = scenario(two, duration=1.5, timing={"period": 0.004, "mode": "realtime"},
                  events=[{"at": 0.8, "action": "swap", "controller": "stiff"}])
    cpus = sorted(os.sched_getaffinity(0))
    manifest, run_dir = run(sc, tmp_path)
    assert manifest["status"] == "completed"
    # the master ran in this process: its priority and pinning are given back afterwards
    assert os.sched_getscheduler(0) == os.SCHED_OTHER and sorted(os.sched_getaffinity(0)) == cpus
    last, others = (f" on CPU {cpus[-1]}", f" on CPU {','.join(map(str, cpus[:-1]))}") if len(cpus) > 1 else ("", "")
    assert manifest["scheduling"] == {"master": f"SCHED_FIFO 50{others}",
                                      "controllers": {"active": 40, "standby": 30}}
    logs = {name: (run_dir / "controllers" / f"{name}.log").read_text() for name in ("pid", "stiff")}
    active, standby = f"SCHED_FIFO 40{last} (active)", f"SCHED_FIFO 30{others} (standby)"
    assert f"scheduling: {active}" in logs["pid"] and standby in logs["pid"]
    stiff = logs["stiff"]
    assert stiff.index(standby) < stiff.index(active)  # raised (and moved to the active CPU) on the swap


def test_lockstep_and_opt_out_stay_at_normal_priority(tmp_path: Path) -> None:
    manifest, run_dir = run(scenario(duration=0.3), tmp_path / "a")
    assert manifest["scheduling"] == {"master": "normal", "controllers": "normal"}
    assert "scheduling" not in (run_dir / "controllers" / "pid.log").read_text()
    rt = scenario(duration=0.3, timing={"period": 0.004, "mode": "realtime"})
    manifest, _ = run(rt, tmp_path / "b", rt_priority=False)
    assert manifest["scheduling"] == {"master": "normal", "controllers": "normal"}


def test_bad_rt_priority_argument_is_one_line_and_exit_2() -> None:
    proc = subprocess.run([sys.executable, "-m", "controllers.geometric", "--connect", "tcp/127.0.0.1:1",
                           "--run", "r", "--rt-priority", "5"], capture_output=True, text=True, check=False,
                          cwd=Path(__file__).resolve().parents[1])
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "--rt-priority" in proc.stderr and "11..99" in proc.stderr


def test_wake_jitter_measures_lateness_and_restores_the_policy() -> None:
    from cosim.timing.jitter import wake_jitter

    before = os.sched_getscheduler(0)
    j = wake_jitter(seconds=0.3, period_s=0.002)
    assert os.sched_getscheduler(0) == before
    p50, p99, p999, worst = (float(j[k]) for k in ("p50_ms", "p99_ms", "p999_ms", "max_ms"))
    assert 0.0 <= p50 <= p99 <= p999 <= worst
    assert j["policy"] == ("SCHED_FIFO 50" if _fifo_permitted() else "normal")
    assert isinstance(j["stalls_over_2ms"], int) and 0 <= j["stalls_over_2ms"] <= 150


def test_platform_probes_record_stalls_and_match_them_to_a_window(tmp_path: Path) -> None:
    import time as _time

    from cosim.timing.jitter import PlatformProbes

    with PlatformProbes(tmp_path, period_s=0.002, record_ms=-1.0) as probes:  # record every wake-up
        _time.sleep(0.5)
    cpus = probes.stalls[:, 0]
    assert set(cpus) == set(probes.cpus) and len(probes.stalls) > 50 * len(probes.cpus)
    assert probes.summary(0.5)["cpus"] == probes.cpus
    # a synthetic 3 ms stall ending at t = 10 ms overlaps a window that ends after 7 ms, not one starting at 11 ms
    probes.stalls = np.array([[0, 10e6, 3.0]])
    assert probes.stall_near(0, 7_500_000) == 3.0
    assert probes.stall_near(11_000_000, 20_000_000) == 0.0
    assert probes.stall_near(0, 6_000_000) == 0.0
