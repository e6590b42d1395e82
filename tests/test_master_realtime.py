"""The master in realtime with real controller processes: deadlines, overruns with lateness, failover when a
controller is killed (SIGKILL) or frozen (SIGSTOP), and a loop that never blocks past a deadline."""

from __future__ import annotations

import math
import os
import signal
import time
from pathlib import Path

import numpy as np

from cosim.master.summary import position_error_mm
from tests.master_helpers import events, run, run_in_thread, scenario, ticks

SLOW_TICKS = [60, 120, 121, 250]


def test_slow_ticks_are_exactly_the_overruns_and_the_run_keeps_flying(tmp_path: Path) -> None:
    # 10 ms period and deadline; the controller takes 12 ms on the slow ticks: 2 ms late (4 ms for the second of
    # two in a row), which the following tick's deadline absorbs, so exactly those ticks miss.
    slow = [{"name": "faulty", "module": "controllers.faulty", "active": True,
             "params": {"slow_ticks": SLOW_TICKS, "slow_ms": 12.0}}]
    sc = scenario(slow, duration=3.0, timing={"period": 0.01, "mode": "realtime"})
    manifest, run_dir = run(sc, tmp_path)
    over = events(run_dir, "overrun")
    assert all(e["policy"] == "hold" and e["missing"] for e in over)
    late = {e["command_tick"]: e for e in events(run_dir, "late_command")}
    # The solver overruns are exactly the slow ticks: each late command carries its solve time, so the log says
    # which misses were the controller's. On a loaded 2-core machine the scheduler can add a rare miss of its
    # own (a command solved in < 1 ms that still arrived late): allowed, but only a few, and told apart.
    solver = sorted(k for k, e in late.items() if e["solve_ms"] >= 12.0)
    assert solver == SLOW_TICKS
    others = sorted({e["tick"] for e in over} - set(SLOW_TICKS))
    assert len(others) <= 3 and all(late[k]["solve_ms"] < 5.0 for k in others if k in late)
    assert set(SLOW_TICKS) <= {e["tick"] for e in over}
    for k in SLOW_TICKS:
        assert late[k]["cause"] == "controller"  # its own stamp says the command left after the deadline
        assert 1.0 < late[k]["lateness_ms"] < 9.0  # ≈ 12 ms − 10 ms (+ 2 ms for tick 121), plus transport
        assert late[k]["missed_cycles"] == math.ceil(late[k]["lateness_ms"] / 10.0) == 1
    t = manifest["timing"]["faulty"]
    assert t["overruns"] == len(SLOW_TICKS) + len(others)
    causes = t["overrun_causes"]
    assert sum(causes.values()) == t["overruns"] and causes["unknown"] == causes["invalid"] == 0
    assert causes["controller"] >= len(SLOW_TICKS)
    assert t["max_ms"] >= 12.0
    df = ticks(run_dir)
    assert list(df.index[df["overrun"]]) == sorted(SLOW_TICKS + others)
    assert manifest["status"] == "completed" and len(df) == 300
    assert np.linalg.norm(position_error_mm(df)[-50:], axis=1).max() < 50.0  # still hovering (mm)
    assert 0.85 < manifest["real_time_factor"] < 1.1


def _wait_tick(master, tick: int, timeout: float = 30.0) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while master.tick < tick or master.status != "running":
        assert time.monotonic() < deadline, "run did not reach the tick in time"
        time.sleep(0.005)


TWO = [
    {"name": "pid", "module": "controllers.geometric", "active": True},
    {"name": "backup", "module": "controllers.geometric"},
]


def test_sigkill_of_the_active_controller_is_detected_and_a_standby_takes_over(tmp_path: Path) -> None:
    sc = scenario(TWO, duration=3.0, timing={"mode": "realtime"})
    master, thread, result = run_in_thread(sc, tmp_path)
    _wait_tick(master, 250)
    proc = next(p for p in master._procs if p.name == "pid")
    assert proc.process is not None
    kill_tick = master.tick
    os.kill(proc.process.pid, signal.SIGKILL)
    thread.join(timeout=60)
    assert not thread.is_alive() and "error" not in result
    run_dir = master.run_dir
    (lost,) = events(run_dir, "controller_lost")
    assert lost["controller"] == "pid" and lost["tick"] - kill_tick <= 10
    (swap,) = events(run_dir, "swap")
    assert swap["to"] == "backup" and swap["source"] == "failover" and swap["tick"] == lost["tick"]
    df = ticks(run_dir)
    assert (df["active"].iloc[swap["tick"]:] == "backup").all()
    assert result["manifest"]["status"] == "completed" and len(df) == 750
    assert abs(df["true_pz"].iloc[-1] - 1.0) < 0.05


def test_sigstop_gives_counted_overruns_then_failover_never_a_hung_master(tmp_path: Path) -> None:
    sc = scenario(TWO, duration=3.0, timing={"mode": "realtime"})
    master, thread, result = run_in_thread(sc, tmp_path)
    _wait_tick(master, 250)
    proc = next(p for p in master._procs if p.name == "pid")
    assert proc.process is not None
    os.kill(proc.process.pid, signal.SIGSTOP)
    stop_tick = master.tick
    try:
        thread.join(timeout=60)
    finally:
        if proc.process.poll() is None:  # the master's shutdown resumes and stops it; make sure regardless
            os.kill(proc.process.pid, signal.SIGCONT)
    assert not thread.is_alive() and "error" not in result
    run_dir = master.run_dir
    unresponsive = next(e for e in events(run_dir, "controller_unresponsive") if e["controller"] == "pid")
    assert unresponsive["missed_ticks"] == 25
    assert 24 <= unresponsive["tick"] - stop_tick <= 30  # 25 misses counting the tick in flight at the stop
    overruns = [e["tick"] for e in events(run_dir, "overrun") if e["controller"] == "pid"]
    assert len(overruns) >= 25
    swap = events(run_dir, "swap")[0]
    assert swap["to"] == "backup" and swap["tick"] == unresponsive["tick"]
    manifest = result["manifest"]
    assert manifest["status"] == "completed" and manifest["timing"]["pid"]["overruns"] >= 25
    assert 0.85 < manifest["real_time_factor"] < 1.1  # the loop kept its pace while the controller was frozen


def test_attach_to_a_controller_started_by_hand(tmp_path: Path) -> None:
    import subprocess
    import sys

    from cosim.bus.session import free_port, wait_for

    port = free_port()
    attach = [{"name": "mine", "module": "controllers.geometric", "active": True, "attach": True}]
    sc = scenario(attach, duration=1.0, timing={"mode": "realtime"})
    _master, thread, result = run_in_thread(sc, tmp_path, run_id="attached", listen=f"tcp/127.0.0.1:{port}")
    # Started by the user, not by the master: it connects to the master's endpoint under the run id, with the
    # credentials file the master wrote for it.
    credentials = tmp_path / "attached" / "private" / "mine.json"
    assert wait_for(lambda: credentials.exists(), 60.0)
    proc = subprocess.Popen([sys.executable, "-m", "controllers.geometric", "--connect", f"tcp/127.0.0.1:{port}",
                             "--run", "attached", "--name", "mine", "--credentials", str(credentials)],
                            stderr=subprocess.PIPE, text=True)
    try:
        thread.join(timeout=60)
        assert not thread.is_alive() and "error" not in result
        assert result["manifest"]["status"] == "completed"
        assert result["manifest"]["timing"]["mine"]["proposals"] >= 240
        assert proc.wait(timeout=15) == 0  # the master's stop message ends it cleanly
    finally:
        if proc.poll() is None:
            proc.kill()
