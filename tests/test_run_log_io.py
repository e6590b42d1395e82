"""I/O faults end a run cleanly as ``io_error``, for real, on a running ``cosim run`` process:
a file size limit (RLIMIT_FSIZE set on the running master), a run directory turned read-only under it (a
read-only bind mount: root ignores file modes, not a read-only mount) and a filesystem that fills up (a 1 MiB
tmpfs). Each must stop the children, keep what was written readable and report the error in one line, no
traceback, within a second of the failed write, then exit non-zero."""

from __future__ import annotations

import contextlib
import json
import resource
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from cosim.log import read_events
from cosim.master.recorder import load_ticks
from tests.master_helpers import REPO

DEMO = REPO / "scenarios" / "demo.toml"


def _start(out: Path, run_id: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(DEMO), "--mode", "lockstep",
                             "--duration", "120", "--out", str(out), "--run-id", run_id],
                            cwd=REPO, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _wait_for_parts(run_dir: Path, n: int = 1, timeout: float = 90.0) -> None:
    deadline = time.monotonic() + timeout
    while len(list((run_dir / "ticks.parts").glob("part-*.rows"))) < n:
        assert time.monotonic() < deadline, "the run never wrote its first parts"
        time.sleep(0.02)


def _controllers_of(run_id: str) -> list[str]:
    return subprocess.run(["pgrep", "-f", f"--run {run_id}"], capture_output=True, text=True).stdout.split()


def _finish(proc: subprocess.Popen[str], run_dir: Path, run_id: str) -> tuple[str, float, dict]:
    """Wait for the master to exit; check the clean io_error ending; return stderr, the time from the failed
    write to the error line on stderr (the run ended, its children stopped), and the io_error event."""
    lines: list[tuple[float, str]] = []
    reader = threading.Thread(target=lambda: lines.extend((time.time(), line) for line in proc.stderr or ()))
    reader.start()
    try:
        proc.wait(timeout=60)
    finally:
        proc.kill()
    exited = time.time()
    reader.join(timeout=10)
    err = "".join(line for _, line in lines)
    assert proc.returncode == 5, err  # io_error (cosim/master/outcome.py)
    assert "Traceback" not in err and "cannot write the run log" in err
    assert len(err.strip().splitlines()) == 1, err
    (event,) = [e for e in read_events(run_dir) if e["event"] == "io_error"]
    lag = lines[0][0] - event["failed_at_unix"]
    print(f"{run_id}: {event['message']}; error reported {lag:.3f} s after the failed write, process gone after "
          f"{exited - event['failed_at_unix']:.3f} s")
    assert exited - event["failed_at_unix"] <= 1.0  # the process is gone within a second (cosim/cli/run.py)
    assert not _controllers_of(run_id)  # children stopped
    ticks = load_ticks(run_dir)  # everything written before the failure is readable
    assert len(ticks) >= 250 and (ticks["tick"].to_numpy() == np.arange(len(ticks))).all()
    assert np.isfinite(ticks["true_pz"]).all()
    return err, lag, event


def test_file_size_limit_ends_the_run_as_io_error_within_a_second(tmp_path: Path) -> None:
    proc = _start(tmp_path, "fsize")
    run_dir = tmp_path / "fsize"
    _wait_for_parts(run_dir)
    # Below one part's float block (~240 kB), above every file so far: on a busy machine the NMPC's overrun events
    # make events.jsonl grow, and it must not be the file that hits the limit (its io_error event would be lost).
    largest = max(p.stat().st_size for p in run_dir.rglob("*") if p.is_file())
    limit = min(max(64 * 1024, largest + 64 * 1024), 192 * 1024)
    resource.prlimit(proc.pid, resource.RLIMIT_FSIZE, (limit, limit))
    _err, lag, event = _finish(proc, run_dir, "fsize")
    assert "File too large" in event["message"]
    assert lag <= 1.0
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert manifest["status"] == "io_error" and "File too large" in manifest["stop_reason"]


@contextlib.contextmanager
def _mount(*args: str) -> Iterator[None]:
    try:
        subprocess.run(["mount", *args], check=True, capture_output=True, text=True)
    except (OSError, subprocess.CalledProcessError) as exc:
        pytest.skip(f"cannot mount here ({' '.join(args)}): {getattr(exc, 'stderr', exc)}".strip())
    try:
        yield
    finally:
        subprocess.run(["umount", "-l", args[-1]], check=False, capture_output=True)


def test_run_directory_turned_read_only_ends_the_run_as_io_error(tmp_path: Path) -> None:
    proc = _start(tmp_path, "readonly")
    run_dir = tmp_path / "readonly"
    try:
        _wait_for_parts(run_dir)
        # A read-only bind mount over the run directory: new files fail with EROFS even for root (the files the
        # master already holds open, events.jsonl among them, stay writable through the mount they were opened on).
        with _mount("--bind", str(run_dir), str(run_dir)):
            subprocess.run(["mount", "-o", "remount,ro,bind", str(run_dir)], check=True)
            _err, lag, event = _finish(proc, run_dir, "readonly")
            assert "Read-only file system" in event["message"]
            assert lag <= 1.0
            assert json.loads((run_dir / "manifest.json").read_text())["status"] == "running"  # could not rewrite
    finally:
        proc.kill()


def test_a_full_filesystem_ends_the_run_as_io_error(tmp_path: Path) -> None:
    small = tmp_path / "small"
    small.mkdir()
    with _mount("-t", "tmpfs", "-o", "size=1m", "tmpfs", str(small)):
        proc = _start(small, "full")
        try:
            _err, lag, event = _finish(proc, small / "full", "full")
        finally:
            proc.kill()
        assert "No space left on device" in event["message"]
        assert lag <= 1.0
        # The failed part was removed, which gave the final manifest its room: the run says what happened.
        manifest = json.loads((small / "full" / "manifest.json").read_text())
        assert manifest["status"] == "io_error"
