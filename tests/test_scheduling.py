"""Realtime runs put the master and its controllers under SCHED_FIFO where permitted (cosim/scheduling.py): every
thread of a process, the active controller above the standbys, re-ranked on a swap, and lockstep left alone."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from tests.master_helpers import run, scenario

PROBE = textwrap.dedent("""
    import os, threading, time
    from cosim.scheduling import set_process_priority
    stop = threading.Event()
    worker = threading.Thread(target=stop.wait)  # started before: must be raised too
    worker.start()
    applied = set_process_priority(20)
    tids = [int(t) for t in os.listdir("/proc/self/task")]
    fifo = all(os.sched_getscheduler(t) == os.SCHED_FIFO for t in tids)
    prio = {os.sched_getparam(t).sched_priority for t in tids}
    back = set_process_priority(None)
    other = all(os.sched_getscheduler(t) == os.SCHED_OTHER for t in tids)
    stop.set()
    print(applied, "|", len(tids), fifo, sorted(prio), "|", back, other)
""")


def _fifo_permitted() -> bool:
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True, check=False).returncode == 0


def test_priority_applies_to_every_thread_and_can_be_dropped_again() -> None:
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[1]).stdout.strip()
    if not _fifo_permitted():
        assert out.startswith("normal (SCHED_FIFO not permitted"), out
        return
    applied, threads, restored = (part.strip() for part in out.split("|"))
    assert applied == "SCHED_FIFO 20"
    n, fifo, prio = threads.split(" ", 2)
    assert int(n) >= 2 and fifo == "True" and prio == "[20]"
    assert restored == "normal True"


@pytest.mark.skipif(not _fifo_permitted(), reason="SCHED_FIFO needs CAP_SYS_NICE on this machine")
def test_realtime_run_ranks_master_active_and_standby_and_re_ranks_on_swap(tmp_path: Path) -> None:
    two = [{"name": "pid", "module": "controllers.geometric", "active": True},
           {"name": "stiff", "module": "controllers.geometric"}]
    sc = scenario(two, duration=1.5, timing={"period": 0.004, "mode": "realtime"},
                  events=[{"at": 0.8, "action": "swap", "controller": "stiff"}])
    manifest, run_dir = run(sc, tmp_path)
    assert manifest["status"] == "completed"
    assert manifest["scheduling"] == {"master": "SCHED_FIFO 50", "controllers": {"active": 40, "standby": 30}}
    logs = {name: (run_dir / "controllers" / f"{name}.log").read_text() for name in ("pid", "stiff")}
    assert "scheduling: SCHED_FIFO 40 (active)" in logs["pid"] and "SCHED_FIFO 30 (standby)" in logs["pid"]
    stiff = logs["stiff"]
    assert stiff.index("SCHED_FIFO 30 (standby)") < stiff.index("SCHED_FIFO 40 (active)")  # raised on the swap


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
