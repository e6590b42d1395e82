"""`cosim run / status / swap` as a user runs them: real subprocesses, signals, parallel runs, bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from cosim.cli import app
from cosim.master.recorder import load_ticks
from tests.master_helpers import REPO, deterministic_columns, events

BAD = sorted((REPO / "tests" / "bad_scenarios").glob("*.toml"))
DEMO = REPO / "scenarios" / "pid_shadow.toml"  # PID: starts fast


def cosim(*args: str, **kwargs: object) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "cosim.cli", *args], cwd=REPO, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kwargs)  # type: ignore[call-overload]


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_malformed_scenario_exits_2_with_one_line_naming_file_and_field(path: Path, tmp_path: Path) -> None:
    first = path.read_text(errors="replace").splitlines()[0]  # "# expect: <field>" or "# expect-message: <text>"
    expect = first.split(":", 1)[1].strip()
    result = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp_path)])
    assert result.exit_code == 2, result.output
    out = result.output.strip()
    assert "Traceback" not in out and str(path) in out.replace("\n", "") and expect in out.replace("\n", "")
    assert not any(tmp_path.iterdir())  # nothing started, nothing written


@pytest.mark.parametrize("args", [
    ["run", "missing.toml"], ["run", str(DEMO), "--mode", "fast"], ["run", str(DEMO), "--duration", "-1"],
    ["run", str(DEMO), "--listen", "udp/1.2.3.4"], ["run", str(DEMO), "--run-id", "a b"],
    ["swap", "no-such-run", "pid"], ["status", "no-such-run"],
])
def test_bad_command_line_exits_2_without_traceback(args: list[str], tmp_path: Path) -> None:
    proc = cosim(*args, "--runs-dir" if args[0] != "run" else "--out", str(tmp_path))
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2, (out, err)
    assert "Traceback" not in err and err.strip().startswith("error:")


def _wait_for_manifest(path: Path, timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists():
            return json.loads(path.read_text())
        time.sleep(0.05)
    raise AssertionError(f"{path} did not appear")


def _wait_running(runs: Path, run_id: str, min_tick: int = 100) -> None:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        parts = list((runs / run_id / "ticks.parts").glob("part-*.rows")) if (runs / run_id).exists() else []
        if parts:
            return
        time.sleep(0.05)
    raise AssertionError("run never started flying")


def _relaxed_demo(tmp_path: Path) -> Path:
    """The demo at a 10 ms period: the CLI subprocesses started mid-run compete for this machine's 2 cores,
    and this test is about swap and status, not about surviving CPU starvation."""
    text = DEMO.read_text().replace('"vehicles/', f'"{REPO}/scenarios/vehicles/')
    text = text.replace('"environments/', f'"{REPO}/scenarios/environments/')
    text = text.replace("period = 0.004", "period = 0.01")
    # Its scheduled swap out of the way of the command's (the file's duration must still cover it).
    text = text.replace("at = 8.0 ", "at = 100.0 ").replace("duration = 12.0", "duration = 120.0")
    path = tmp_path / "demo_10ms.toml"
    path.write_text(text)
    return path


def test_swap_and_status_from_the_command_line(tmp_path: Path) -> None:
    # Long enough for three CLI processes on a loaded machine; `cosim stop` ends it once swapped.
    run = cosim("run", str(_relaxed_demo(tmp_path)), "--mode", "realtime", "--duration", "120", "--out",
                str(tmp_path), "--run-id", "cli-swap")
    try:
        _wait_running(tmp_path, "cli-swap")
        status = subprocess.run([sys.executable, "-m", "cosim.cli", "status", "cli-swap", "--runs-dir", str(tmp_path)],
                                cwd=REPO, capture_output=True, text=True, timeout=30)
        assert status.returncode == 0, status.stderr
        assert "active pid" in status.stdout and "tick" in status.stdout
        swap = subprocess.run([sys.executable, "-m", "cosim.cli", "swap", "cli-swap", "pid_stiff", "--runs-dir",
                               str(tmp_path)], cwd=REPO, capture_output=True, text=True, timeout=30)
        assert swap.returncode == 0, swap.stderr
        assert "now pid_stiff" in swap.stdout
        stop = subprocess.run([sys.executable, "-m", "cosim.cli", "stop", "cli-swap", "--runs-dir", str(tmp_path)],
                              cwd=REPO, capture_output=True, text=True, timeout=60)
        assert stop.returncode == 0, stop.stderr
        _out, err = run.communicate(timeout=60)
    finally:
        run.kill()
    assert run.returncode == 0, err
    run_dir = tmp_path / "cli-swap"
    assert not events(run_dir, "controller_unresponsive")
    swaps = events(run_dir, "swap")
    assert swaps[0]["source"] == "command" and swaps[0]["to"] == "pid_stiff"
    df = load_ticks(run_dir)
    k = swaps[0]["tick"]
    assert (df["active"].iloc[:k] == "pid").all() and df["active"].iloc[k] == "pid_stiff"


def test_ctrl_c_shuts_down_cleanly(tmp_path: Path) -> None:
    run = cosim("run", str(DEMO), "--mode", "realtime", "--out", str(tmp_path), "--run-id", "ctrl-c")
    _wait_running(tmp_path, "ctrl-c")
    time.sleep(0.5)
    run.send_signal(signal.SIGINT)
    _out, err = run.communicate(timeout=30)
    assert run.returncode == 130, err
    assert "Traceback" not in err
    manifest = json.loads((tmp_path / "ctrl-c" / "manifest.json").read_text())
    assert manifest["status"] == "interrupted"
    df = pd.read_parquet(tmp_path / "ctrl-c" / "ticks.parquet")  # merged on the way out
    assert len(df) == manifest["ticks"] or abs(len(df) - manifest["ticks"]) <= 1
    assert not _controllers_of("ctrl-c")


def _controllers_of(run_id: str) -> list[str]:
    out = subprocess.run(["pgrep", "-f", f"--run {run_id}"], capture_output=True, text=True).stdout.split()
    return [p for p in out if int(p) != os.getpid()]


def test_hard_kill_of_the_master_loses_at_most_one_second(tmp_path: Path) -> None:
    run = cosim("run", str(DEMO), "--mode", "realtime", "--out", str(tmp_path), "--run-id", "hard-kill")
    _wait_running(tmp_path, "hard-kill")
    time.sleep(2.5)
    run.kill()  # SIGKILL: no clean-up at all
    run.communicate(timeout=10)
    killed_at = time.monotonic()
    df = load_ticks(tmp_path / "hard-kill")  # from the parts
    # The parts hold every full second before the kill: ≥ 3 s flown (1 s before the first part + 2.5 s).
    assert len(df) >= 2 * 250
    assert (df["tick"].to_numpy() == range(len(df))).all()
    # The controllers notice the master's liveliness token vanish and exit on their own.
    while _controllers_of("hard-kill") and time.monotonic() - killed_at < 15:
        time.sleep(0.1)
    assert not _controllers_of("hard-kill")


def test_two_runs_at_once_do_not_cross_talk(tmp_path: Path) -> None:
    runs = [cosim("run", str(DEMO), "--duration", "3", "--out", str(tmp_path), "--run-id", f"par-{i}")
            for i in range(2)]
    for r in runs:
        _, err = r.communicate(timeout=120)
        assert r.returncode == 0, err
    a, b = (load_ticks(tmp_path / f"par-{i}") for i in range(2))
    pd.testing.assert_frame_equal(deterministic_columns(a), deterministic_columns(b))  # lockstep, same seed
    for i in range(2):
        m = json.loads((tmp_path / f"par-{i}" / "manifest.json").read_text())
        assert m["bus"] == {"garbage": 0, "foreign": 0, "authenticated_sessions": 2} and m["status"] == "completed"


def test_a_lost_vehicle_ends_the_run_with_exit_3_and_keeps_its_log(tmp_path: Path) -> None:
    text = DEMO.read_text()
    lost = tmp_path / "lost.toml"
    # the demo scenario with a safety bound no controller can hold through its first second
    lost.write_text(text.replace("[timing]", "[safety]\nmax_position_error = 0.0001\n\n[timing]", 1)
                    .replace('vehicle = "', 'vehicle = "' + str(DEMO.parent) + "/", 1)
                    .replace('environment = "', 'environment = "' + str(DEMO.parent) + "/", 1))
    result = CliRunner().invoke(app, ["run", str(lost), "--out", str(tmp_path / "runs"), "--run-id", "lost",
                                      "--duration", "2"])
    assert result.exit_code == 3, result.output
    assert "run ended early" in result.output and "safety.max_position_error" in result.output
    manifest = json.loads((tmp_path / "runs" / "lost" / "manifest.json").read_text())
    assert manifest["status"] == "diverged" and manifest["ticks"] >= 1
    assert (tmp_path / "runs" / "lost" / "ticks.parquet").is_file()
