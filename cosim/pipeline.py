"""``make thesis`` as one driver (``python -m cosim.pipeline``): collect data with the nominal NMPC, train the
two GPs, fly the four thesis controllers, write one report — with what does not change cached and what is
independent run side by side.

Cached by a hash of their inputs under ``build/thesis/``: the collection run (scenario, vehicle and environment
files, the FMU's input hash, every source file under cosim/ and controllers/) and each GP model (the collection
key, the training options, the same sources). A second ``make thesis`` with nothing changed flies only the
evaluation runs. The two trainings run concurrently (one torch thread each), then the evaluation runs, two at
a time (lockstep: their results do not depend on the machine's load). Every step's output goes to
``runs/thesis/logs/<step>.log``; the output has one line per stage and per finished step, and on a terminal a
live display (:class:`Board`: stages done of five, the running stage's steps done of its total and which run).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

from cosim.config.loading import repo_root
from cosim.console import console, progress_bar

OUT = Path("runs/thesis")
CACHE = Path("build/thesis")
#: The thesis's training recipe (docs/gp_nmpc.md): 0.4 s windows, a 0.3 m floor, all samples, 150 steps.
TRAIN = ["--stride", "100", "--min-lengthscale", "0.3", "--hyper-spacing", "0", "--iters", "150"]
FEATURE_SETS = ("minimized", "extended")
EVALUATION = ("nmpc", "gp_minimized", "gp_extended", "do_nmpc")
STAGES = 5
#: ``on_step(running, done, total)``: the names of the steps running now, steps finished of ``total``.
StepHook = Callable[[list[str], int, int], None]


@dataclass
class Step:
    name: str
    cmd: list[str]
    env: dict[str, str] | None = None


def sources_hash(root: Path) -> str:
    """sha256 over every source file that can change a run's or a training's result."""
    h = hashlib.sha256()
    for sub in ("cosim", "controllers", "scenarios"):
        for path in sorted((root / sub).rglob("*")):
            if path.suffix in (".py", ".c", ".h", ".toml") and "__pycache__" not in path.parts:
                h.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    fmu_inputs = root / "fmus" / "build" / "Multirotor.fmu.inputs-sha256"
    if fmu_inputs.exists():
        h.update(fmu_inputs.read_bytes())
    return h.hexdigest()


def key(*parts: str) -> str:
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:16]


class Board:
    """The live display of ``make thesis`` (drawn on a terminal only): a bar over the five stages and one over
    the current stage's steps, naming those running. The stage lines are printed in any case."""

    def __init__(self, stages: int = STAGES, target: Console | None = None) -> None:
        self.console = target or console
        self.bar = progress_bar(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                                TextColumn("{task.fields[info]}"), TimeElapsedColumn(), target=self.console)
        self.total, self.begun = stages, 0
        self.stages = self.bar.add_task("make thesis", total=stages, info="")
        self.steps = self.bar.add_task("  steps", total=1, info="", visible=False)

    def __enter__(self) -> Board:
        self.bar.start()
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.bar.stop()

    def stage(self, text: str) -> None:
        """Stage ``text`` begins: its line ``n/5 text``; the stage bar counts those before it."""
        self.bar.update(self.stages, completed=self.begun, info=text.split(" (")[0])
        self.begun += 1
        self.console.print(f"{self.begun}/{self.total} {text}", highlight=False)
        self.bar.update(self.steps, visible=False)

    def on_step(self, running: list[str], done: int, total: int) -> None:
        """:data:`StepHook` for :func:`run_steps`."""
        self.bar.update(self.steps, total=total, completed=done, info=", ".join(running), visible=True)

    def done(self) -> None:
        self.bar.update(self.stages, completed=self.total, info="done")


def run_steps(steps: Sequence[Step], logs: Path, parallel: int, on_step: StepHook | None = None) -> None:
    """Run ``steps`` at most ``parallel`` at a time; exit with the first failure's code, naming its log.
    ``on_step`` hears which run and how many are done as steps start and finish."""
    pending = list(steps)
    running: list[tuple[Step, subprocess.Popen[bytes], float, IO[bytes]]] = []
    done = 0
    while pending or running:
        while pending and len(running) < parallel:
            step = pending.pop(0)
            out: IO[bytes] = (logs / f"{step.name}.log").open("wb")
            env = dict(os.environ, **(step.env or {}))
            proc = subprocess.Popen(step.cmd, stdout=out, stderr=subprocess.STDOUT, env=env)
            running.append((step, proc, time.monotonic(), out))
        if on_step is not None:
            on_step([r[0].name for r in running], done, len(steps))
        time.sleep(0.2)
        for item in list(running):
            step, proc, start, log = item
            if proc.poll() is None:
                continue
            log.close()
            running.remove(item)
            if proc.returncode != 0:
                for _s, other, _t, _l in running:
                    other.terminate()
                console.print(f"[bold red]failed[/] {step.name} (exit {proc.returncode}): see "
                              f"{logs / (step.name + '.log')}", highlight=False, soft_wrap=True)
                raise SystemExit(proc.returncode)
            done += 1
            console.print(f"  done {step.name} ({time.monotonic() - start:.0f} s)", highlight=False)
    if on_step is not None and steps:
        on_step([], done, len(steps))


def cosim(*args: str) -> list[str]:
    return [sys.executable, "-m", "cosim.cli", *args]


def collect(src: str, logs: Path, on_step: StepHook | None = None) -> Path:
    """The collection run, flown only when no run with the same inputs is cached."""
    run_id = f"collect-{key(src, 'thesis_collect')}"
    run_dir = CACHE / run_id
    if (run_dir / "ticks.parquet").exists():
        console.print(f"  cached collection run {run_dir}", highlight=False)
        return run_dir
    shutil.rmtree(run_dir, ignore_errors=True)
    run_steps([Step("collect", cosim("run", "scenarios/thesis_collect.toml", "--mode", "lockstep", "--out",
                                     str(CACHE), "--run-id", run_id))], logs, 1, on_step)
    return run_dir


def train(src: str, collect_dir: Path, logs: Path, on_step: StepHook | None = None) -> None:
    """The GP models, trained concurrently when not cached; installed where the scenarios expect them."""
    threads = str(max(1, (os.cpu_count() or 2) // len(FEATURE_SETS)))
    steps, installs = [], []
    for fs in FEATURE_SETS:
        cached = CACHE / f"gp_{fs}-{key(src, collect_dir.name, fs, *TRAIN)}.safetensors"
        installs.append((cached, Path("build/gp") / f"thesis_{fs}.safetensors"))
        if cached.exists():
            console.print(f"  cached GP {fs}: {cached}", highlight=False)
            continue
        steps.append(Step(f"train_{fs}", cosim("train-gp", str(collect_dir), "-o", str(cached), "--feature-set",
                                               fs, *TRAIN), env={"OMP_NUM_THREADS": threads,
                                                                 "MKL_NUM_THREADS": threads}))
    run_steps(steps, logs, len(FEATURE_SETS), on_step)
    for cached, target in installs:
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(cached, target)


def main(argv: Sequence[str] = ()) -> int:
    parallel = int(argv[0]) if argv else 2
    os.chdir(repo_root())
    start = time.monotonic()
    shutil.rmtree(OUT, ignore_errors=True)
    logs = OUT / "logs"
    logs.mkdir(parents=True)
    CACHE.mkdir(parents=True, exist_ok=True)
    src = sources_hash(Path("."))
    console.print(f"[bold]make thesis[/]: logs in {logs}/, cache in {CACHE}/ (inputs {src[:12]})", highlight=False)
    with Board() as board:
        board.stage("data collection (nominal NMPC, 30 s lockstep)")
        collect_dir = collect(src, logs, board.on_step)
        board.stage("GP training (minimized and extended, concurrently)")
        train(src, collect_dir, logs, board.on_step)
        board.stage("GP-NMPC builds (cached by hash)")
        run_steps([Step("prebuild", [sys.executable, "-m", "controllers.gp_nmpc", "--prebuild",
                                     *(f"build/gp/thesis_{fs}.safetensors" for fs in FEATURE_SETS)])],
                  logs, 1, board.on_step)
        board.stage(f"the four thesis runs (30 s lockstep each, {parallel} at a time)")
        run_steps([Step(name, cosim("run", f"scenarios/thesis_{name}.toml", "--mode", "lockstep", "--out",
                                    str(OUT), "--run-id", name)) for name in EVALUATION], logs, parallel, board.on_step)
        board.stage("report")
        run_steps([Step("report", cosim("report", *(str(OUT / n) for n in EVALUATION), "--out",
                                        str(OUT / "report")))], logs, 1, board.on_step)
        board.done()
    console.print(f"[bold]done[/] in {time.monotonic() - start:.0f} s: {OUT / 'report' / 'index.html'} and "
                  f"{OUT / 'report' / 'report.md'}", highlight=False, soft_wrap=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
