"""`cosim status | swap | stop RUN`: RUN is the id or the run directory the run printed; any other RUN is one
line and exit 2 (never a traceback)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cosim.cli import app
from tests.master_helpers import REPO

DEMO = REPO / "scenarios" / "pid_shadow.toml"  # PID: starts fast


def _finished(tmp_path: Path, run_id: str = "done-1") -> Path:
    run_dir = tmp_path / "elsewhere" / run_id
    run_dir.mkdir(parents=True)
    manifest = {"run_id": run_id, "status": "completed", "ticks": 250,
                "controllers": {"active": "pid", "active_at_end": "pid", "all": [{"name": "pid"}]},
                "timing": {"pid": {"p50_ms": 0.1, "p99_ms": 0.2, "overruns": 0}}}
    (run_dir / "manifest.json").write_text(json.dumps(manifest))
    return run_dir


def _invoke(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(app, list(args))
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    return result.exit_code, result.output


@pytest.mark.parametrize("form", ["path", "path/", "id"])
def test_status_of_a_finished_run_by_path_or_id(tmp_path: Path, form: str) -> None:
    run_dir = _finished(tmp_path)
    arg = {"path": str(run_dir), "path/": f"{run_dir}/", "id": "done-1"}[form]
    code, out = _invoke("status", arg, "--runs-dir", str(run_dir.parent))
    assert code == 0, out
    assert out.startswith("done-1: completed, 250 ticks")


def _bad_dirs(tmp_path: Path) -> dict[str, str]:
    (tmp_path / "empty").mkdir()
    (tmp_path / "file.txt").write_text("x")
    for name, text in {"notjson": "{", "list": "[1]", "nostatus": '{"run_id": "nostatus"}',
                       "badid": '{"run_id": "a/b", "status": "running", "controllers": {}}',
                       "noendpoint": '{"run_id": "noendpoint", "status": "running", "controllers": {"all": []}}'
                       }.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "manifest.json").write_text(text)
    return {"empty": str(tmp_path / "empty"), "file": str(tmp_path / "file.txt"), "missing-id": "no-such-run",
            "missing-path": "runs/no-such-run/", "wildcard": "runs/*", "blank": "", "spaces": "a b",
            "long": "x" * 300, "dots": "..", "root": "/", **{n: str(tmp_path / n) for n in
                                                            ("notjson", "list", "nostatus", "badid", "noendpoint")}}


@pytest.mark.parametrize("command", ["status", "swap", "stop"])
def test_any_bad_run_argument_is_one_line_and_exit_2(tmp_path: Path, command: str) -> None:
    for what, arg in _bad_dirs(tmp_path).items():
        extra = ["pid"] if command == "swap" else []
        code, out = _invoke(command, arg, *extra, "--runs-dir", str(tmp_path))
        assert code == 2, (what, out)
        lines = out.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error:") and "Traceback" not in out, (what, out)


def test_status_and_stop_take_the_directory_the_run_printed(tmp_path: Path) -> None:
    out = tmp_path / "my-out"
    run = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(DEMO), "--mode", "realtime", "--duration",
                            "60", "--out", str(out)], cwd=REPO, text=True, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE)
    try:
        assert run.stdout is not None
        first = run.stdout.readline()  # "run <run_id> → <out>/<run_id>/"
        printed = re.search(r"→ (\S+/)\s*$", first)
        assert printed, first
        run_dir = printed.group(1)
        deadline = time.monotonic() + 60
        while not list(Path(run_dir).glob("ticks.parts/part-*.rows")) and time.monotonic() < deadline:
            time.sleep(0.05)
        status = subprocess.run([sys.executable, "-m", "cosim.cli", "status", run_dir], cwd=REPO,
                                capture_output=True, text=True, timeout=30)
        assert status.returncode == 0, status.stderr
        assert "active pid" in status.stdout and "tick" in status.stdout
        stop = subprocess.run([sys.executable, "-m", "cosim.cli", "stop", run_dir], cwd=REPO,
                              capture_output=True, text=True, timeout=60)
        assert stop.returncode == 0, stop.stderr
        run.communicate(timeout=60)
    finally:
        run.kill()
    assert run.returncode == 0
    assert json.loads((Path(run_dir) / "manifest.json").read_text())["status"] == "stopped"
