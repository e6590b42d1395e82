"""Progress displays of the long commands (`sweep`, `identify`, `make thesis`): nothing of a bar reaches a pipe,
and on a terminal (forced: ``FORCE_COLOR=1`` or rich's ``force_terminal``) the bar is driven by the real work,
its counts going up. Real sweeps (master, FMU, controller processes), a real identification, real subprocesses.
"""

from __future__ import annotations

import dataclasses
import io
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from rich.console import Console

from benchmarks.identify_data import ENVIRONMENTS, SPECS, VEHICLES, fly
from cosim.closure.commands import closure_stages, run_closure
from cosim.console import stage_progress
from cosim.pipeline import Board, Step, run_steps
from tests.master_helpers import REPO


def bar_counts(text: str, title: str, total: int) -> list[int]:
    """The ``done`` of every frame of the bar called ``title`` (``title ━━━╸━━ done/total``) in ``text``."""
    frames = ANSI.sub("", text).replace("\r", "\n")
    return [int(m) for m in re.findall(rf"{title} +[━╸╺]+ (\d+)/{total}", frames)]


ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
TWO_POINTS = f"""
name = "tiny"
scenario = "{REPO / "scenarios" / "wall_hover.toml"}"
duration = 0.5
mode = "lockstep"
settle = 0.0
[grid]
"reference.position[0]" = [0.9, 1.0]
"""


def _cosim(*args: str, terminal: bool, cwd: Path) -> subprocess.CompletedProcess[str]:
    """The real entry point, stdout and stderr pipes; ``terminal``: rich told to draw as on a terminal."""
    env = {k: v for k, v in os.environ.items() if k not in ("FORCE_COLOR", "COLUMNS", "TTY_COMPATIBLE")}
    env["PYTHONPATH"] = str(REPO)
    if terminal:
        env.update(FORCE_COLOR="1", COLUMNS="160")
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=120, env=env)


@pytest.mark.parametrize("terminal", [False, True], ids=["pipe", "terminal"])
def test_sweep_bar_only_on_a_terminal_counting_points(terminal: bool, tmp_path: Path) -> None:
    (tmp_path / "tiny.toml").write_text(TWO_POINTS)
    result = _cosim("sweep", "tiny.toml", "--out", "out", "--workers", "1", terminal=terminal, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "2/2 completed" in ANSI.sub("", result.stdout)
    counts = bar_counts(result.stdout + result.stderr, "tiny", 2)
    if not terminal:
        assert counts == [] and "0/2" not in result.stdout, result.stdout
        assert "\r" not in result.stdout and "\x1b" not in result.stdout
        return
    assert counts[0] == 0 and counts[-1] == 2, result.stdout
    assert counts == sorted(counts) and 1 in counts  # each point ticks the bar (a run takes > 1 s: a frame)


@pytest.fixture(scope="module")
def small_log(fmu_path: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """12 s of the com_offset dataset (FMU + geometric controller, sensor noise): identify takes ~10 s on it."""
    spec = dataclasses.replace(SPECS["com_offset"], duration=12.0)
    path = tmp_path_factory.mktemp("progress") / "com_offset_12s.parquet"
    fly(spec, fmu_path).to_parquet(path)
    return path, VEHICLES / spec.vehicle, ENVIRONMENTS / spec.environment


def test_identify_drives_its_stage_bar_in_order(small_log: tuple[Path, Path, Path], tmp_path: Path) -> None:
    log, vehicle, env = small_log
    stages = closure_stages(gp=False, closed_loop=False)
    heard: list[str] = []
    screen = Console(file=io.StringIO(), force_terminal=True, width=140)
    with stage_progress("identify", stages, target=screen) as stage:
        outcome = run_closure(log, vehicle, env, out_dir=tmp_path, gp=False,
                              stage=lambda name: (heard.append(name), stage(name)))
    assert heard == stages == ["reading the log", "residual", "search over effect sets", "model file",
                               "open-loop prediction", "report"]
    assert [e.name for e in outcome.identification.effects] == ["com_offset"]
    frames = ANSI.sub("", screen.file.getvalue())  # type: ignore[attr-defined]
    counts = bar_counts(frames, "identify", 6)
    assert counts == sorted(counts) and 2 in counts and counts[-1] == 6, frames
    assert "search over effect sets…" in frames  # the seconds-long search is on screen while it runs


def test_identify_on_a_pipe_prints_its_summary_and_no_bar(small_log: tuple[Path, Path, Path],
                                                          tmp_path: Path) -> None:
    log, vehicle, env = small_log
    result = _cosim("identify", str(log), "--vehicle", str(vehicle), "--env", str(env), "--no-gp", "--out",
                    str(tmp_path / "out"), terminal=False, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "held-out residual RMS" in result.stdout and "com_offset" in result.stdout
    assert bar_counts(result.stdout + result.stderr, "identify", 6) == [] and "\x1b" not in result.stdout
    assert "search over effect sets" not in result.stdout + result.stderr


_THESIS_STEPS = """
import sys
from pathlib import Path
from rich.console import Console
from cosim.pipeline import Board, Step, run_steps
nap = [sys.executable, "-c", "import time; time.sleep(0.4)"]
with Board(2) as board:
    board.stage("naps (two at a time)")
    run_steps([Step(f"nap{i}", nap) for i in range(3)], Path(sys.argv[1]), 2, board.on_step)
    board.stage("one more")
    run_steps([Step("last", nap)], Path(sys.argv[1]), 1, board.on_step)
    board.done()
"""


@pytest.mark.parametrize("terminal", [False, True], ids=["pipe", "terminal"])
def test_thesis_board_in_a_subprocess(terminal: bool, tmp_path: Path) -> None:
    """`make thesis`'s display around real step processes: stage lines always, the bar only on a terminal."""
    env = {k: v for k, v in os.environ.items() if k not in ("FORCE_COLOR", "COLUMNS", "TTY_COMPATIBLE")}
    env.update(PYTHONPATH=str(REPO), **({"FORCE_COLOR": "1", "COLUMNS": "120"} if terminal else {}))
    result = subprocess.run([sys.executable, "-c", _THESIS_STEPS, str(tmp_path)], capture_output=True, text=True,
                            timeout=60, env=env)
    assert result.returncode == 0, result.stderr
    text = ANSI.sub("", result.stdout)
    assert "1/2 naps (two at a time)" in text and "2/2 one more" in text and "done nap2" in text
    stages, steps = bar_counts(text, "make thesis", 2), bar_counts(text, "steps", 3)
    if not terminal:
        assert stages == steps == [] and "\r" not in text, text
        return
    assert stages[0] == 0 and stages == sorted(stages) and stages[-1] == 2, text
    assert steps[0] == 0 and steps == sorted(steps) and 2 in steps, text  # follows the runs as they finish


def test_run_steps_hook_hears_running_steps_and_counts(tmp_path: Path) -> None:
    heard: list[tuple[list[str], int, int]] = []
    nap = [sys.executable, "-c", "import time; time.sleep(0.3)"]
    run_steps([Step(f"nap{i}", nap) for i in range(3)], tmp_path, 2, lambda r, d, t: heard.append((r, d, t)))
    assert heard[0] == (["nap0", "nap1"], 0, 3) and heard[-1] == ([], 3, 3)
    done = [d for _r, d, _t in heard]
    assert done == sorted(done) and any(0 < d < 3 for d in done)
    assert all(len(r) <= 2 for r, _d, _t in heard)
    screen = Console(file=io.StringIO(), force_terminal=True, width=120)
    with Board(1, target=screen) as board:
        board.stage("naps")
        run_steps([Step("nap", nap)], tmp_path, 1, board.on_step)
        board.done()
    frames = ANSI.sub("", screen.file.getvalue())  # type: ignore[attr-defined]
    assert "1/1 naps" in frames and bar_counts(frames, "make thesis", 1)[-1] == 1, frames
