"""Typer command function for ``cosim sweep`` (registered on the app in cosim/cli/__init__.py).

Bad input (the sweep file, the base scenario, any variant, an option) prints one line ``error: …`` naming the
file and the variant or field, and exits 2 without a traceback. A sweep whose runs all completed exits 0; one
with failed runs still writes the table and the plots, lists the failures, and exits 1; Ctrl-C exits 130.
"""

from __future__ import annotations

import signal
from pathlib import Path
from types import FrameType
from typing import Annotated, Any

import typer
from rich.markup import escape
from rich.table import Table

from cosim.console import console, err_console, fail, progress_bar

_fail = fail


def _sigterm(_signum: int, _frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def sweep_cmd(
    sweep: Annotated[Path, typer.Argument(help="sweep file (TOML): base scenario, grid, Monte-Carlo, controllers")],
    engine: Annotated[str, typer.Option(help="local (process pool) | ray")] = "local",
    address: Annotated[str | None, typer.Option(help="Ray cluster address (default: a local Ray)")] = None,
    out: Annotated[Path | None, typer.Option(help="output directory (default sweeps/<name>)")] = None,
    workers: Annotated[int | None, typer.Option(help="runs in parallel (default: the cores / Ray CPUs)")] = None,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="check the sweep, list its variants, run nothing")] = False,
) -> None:
    """Fly every variant of a sweep (resumable), then write one table (parquet) and summary plots."""
    from cosim.config.errors import ConfigError
    from cosim.sweep.engines import ENGINES, ray_available
    from cosim.sweep.variants import load_sweep

    if engine not in ENGINES:
        raise _fail(f"--engine: expected one of {', '.join(ENGINES)}, got {engine!r}")
    if address is not None and engine != "ray":
        raise _fail("--address: only with --engine ray")
    if workers is not None and not 1 <= workers <= 4096:
        raise _fail(f"--workers: expected 1 <= N <= 4096, got {workers}")
    if engine == "ray" and not ray_available():
        raise _fail("--engine ray: ray is not installed (pip install 'cosim[sweep]')")
    try:
        with console.status("checking the sweep…"):
            loaded = load_sweep(sweep)
    except ConfigError as exc:
        raise _fail(str(exc)) from None
    if not loaded.variants:
        raise _fail(f"{sweep}: the sweep has no variants")
    if dry_run:
        _print_variants(loaded)
        return
    from cosim.sweep.driver import default_out, run_sweep

    out_dir = out if out is not None else default_out(loaded)
    result = _run_with_progress(loaded, out_dir, engine, workers, address, run_sweep)
    _print_summary(result, loaded)
    if result.failed:
        raise typer.Exit(1)


def _run_with_progress(loaded: Any, out_dir: Path, engine: str, workers: int | None, address: str | None,
                       run_sweep: Any) -> Any:
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from cosim.sweep.results import ResultStore

    store = ResultStore(out_dir)
    todo = sum(1 for v in loaded.variants if not store.finished(v.key))
    skipped = len(loaded.variants) - todo
    where = f"{engine}" + (f" at {address}" if address else "") + (f", {workers} workers" if workers else "")
    console.print(f"[bold]{loaded.name}[/]: {len(loaded.variants)} variants, {skipped} already completed, "
                  f"{todo} to run ({where}) → {out_dir}/"
                  + (f"  ({loaded.duplicates} duplicate variants dropped)" if loaded.duplicates else ""))
    # Points done/total, failures, the last run, elapsed and ETA; left on screen when done (a terminal only).
    progress = progress_bar(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                            TextColumn("[red]{task.fields[failed]} failed[/]"), TextColumn("{task.fields[last]}"),
                            TimeElapsedColumn(), TimeRemainingColumn(), transient=False)
    failed = 0
    previous = signal.signal(signal.SIGTERM, _sigterm)
    try:
        with progress:
            task = progress.add_task(loaded.name, total=todo, failed=0, last="")

            def report(row: dict[str, Any], done: int, total: int) -> None:
                nonlocal failed
                failed += row.get("status") != "completed"
                progress.update(task, completed=done, failed=failed,
                                last=f"{row.get('run_id', '')} {row.get('status', '')}")

            return run_sweep(loaded, out=out_dir, engine=engine, workers=workers, address=address,
                             progress=report)
    except KeyboardInterrupt:
        err_console.print("interrupted: finished runs are kept; run the same command again to resume")
        raise typer.Exit(130) from None
    except ValueError as exc:  # engine options
        raise _fail(str(exc)) from None
    finally:
        signal.signal(signal.SIGTERM, previous)


def _print_variants(loaded: Any) -> None:
    table = Table(title=f"{loaded.name}: {len(loaded.variants)} variants", title_justify="left")
    for col in ("#", "run id", "controller", "seed", "parameters"):
        table.add_column(col)
    for v in loaded.variants:
        table.add_row(str(v.index), v.run_id, v.controller, str(v.seed), escape(v.label(200, identity=False)))
    console.print(table)


def _print_summary(result: Any, loaded: Any) -> None:
    df = result.table
    completed = int((df["status"] == "completed").sum())
    console.print(f"{completed}/{len(df)} completed ({result.ran} run now, {result.skipped} skipped as done), "
                  f"{len(result.failed)} failed")
    if "e_rms_mm" in df and completed:
        summary = Table(title="tracking error per controller (completed runs, after "
                              f"{loaded.spec.settle:g} s)", title_justify="left")
        for col in ("controller", "runs", "RMS |e| median mm", "min", "max", "overruns"):
            summary.add_column(col, justify="left" if col == "controller" else "right")
        done = df[df["status"] == "completed"]
        for ctrl, sub in done.groupby("controller", sort=False):
            e = sub["e_rms_mm"]
            summary.add_row(str(ctrl), str(len(sub)), f"{e.median():.2f}", f"{e.min():.2f}", f"{e.max():.2f}",
                            str(int(sub["overruns"].sum())))
        console.print(summary)
    for row in result.failed:
        first = (row.get("error") or row.get("status") or "").strip().splitlines()
        console.print(f"[red]failed[/] #{row.get('index')} {row.get('run_id')}: "
                      f"{escape(first[0] if first else '?')}", highlight=False, soft_wrap=True)
    console.print(f"table: {result.table_path}" + (f"; plots: {result.plots[0].parent}/" if result.plots else ""))
