"""Typer command functions for ``cosim report`` and ``cosim compare`` (registered on the app in cosim/cli/__init__.py).

Bad input prints one line ``error: <path>: <what>`` on stderr and exits 2, without a traceback.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

from cosim.analysis.report import AnalysisError
from cosim.console import console, err_console, fail

SHOW_PROGRESS_AFTER_S = 1.0


def _fail(exc: AnalysisError) -> typer.Exit:
    return fail(str(exc))


@contextmanager
def _progress(enabled: bool) -> Iterator[Callable[[str], None]]:
    """A step callback that shows a rich spinner on stderr, only once the work has taken over a second."""
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    start = time.monotonic()
    bar: Progress | None = None
    task = None

    def step(message: str) -> None:
        nonlocal bar, task
        if not enabled:
            return
        if bar is None and time.monotonic() - start > SHOW_PROGRESS_AFTER_S:
            bar = Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(),
                           console=err_console, transient=True)
            bar.start()
            task = bar.add_task(message)
        if bar is not None and task is not None:
            bar.update(task, description=message)

    try:
        yield step
    finally:
        if bar is not None:
            bar.stop()


SkipOption = Annotated[float, typer.Option("--skip", help="seconds of settling to leave out of statistics")]


def report_cmd(
    run_dirs: Annotated[list[Path], typer.Argument(help="run directories (runs/<run_id>/)", metavar="RUN_DIR",
                                                 show_default=False)],
    out: Annotated[Path | None, typer.Option(help="output directory (default: RUN/report/ for one run, "
                                                  "reports/<timestamp>/ for several)")] = None,
    skip: SkipOption = 2.0,
) -> None:
    """Time series with the run's events, tables, spectra, solve times, overruns: index.html + report.md."""
    from cosim.analysis.report import write_report

    try:
        with _progress(len(run_dirs) > 1) as step:
            path = write_report(run_dirs, out, skip, step)
    except AnalysisError as exc:
        raise _fail(exc) from None
    console.print(f"report: {path / 'index.html'} (open in a browser; report.md, report.json and PNGs beside it)",
                  highlight=False, soft_wrap=True)


def compare_cmd(
    run_a: Annotated[Path, typer.Argument(help="baseline run directory (e.g. the big room)", metavar="RUN_A",
                                           show_default=False)],
    run_b: Annotated[Path, typer.Argument(help="run directory compared with it", metavar="RUN_B", show_default=False)],
    out: Annotated[Path | None, typer.Option(help="output directory (default: reports/<timestamp>/)")] = None,
    skip: SkipOption = 2.0,
) -> None:
    """Chapter-3 comparison of two runs: normalised box plots, spectra, cross-spectra, Mann–Whitney tests."""
    from cosim.analysis.compare import write_compare

    try:
        with _progress(True) as step:
            path = write_compare(run_a, run_b, out, skip, step)
    except AnalysisError as exc:
        raise _fail(exc) from None
    console.print(f"comparison: {path / 'report.md'} (report.json, PNGs)", highlight=False, soft_wrap=True)
