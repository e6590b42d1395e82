"""``cosim bench …``: compare benchmark results, print the history, promote results to the baseline.

Registered in cosim/cli/__init__.py with ``app.add_typer(bench_app, name="bench")``.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table
from rich.text import Text

from cosim.console import console, err_console, fail
from cosim.timing.history import BASELINE, HISTORY, RESULTS, read_history

bench_app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
                        help="Benchmark results: compare, history, baseline.")
_fail = fail


def _num(x: float) -> str:
    if x == 0:
        return "0"
    a = abs(x)
    if a >= 1000 or float(x).is_integer():
        return f"{x:,.0f}"
    if a >= 100:
        return f"{x:.1f}"
    if a >= 1:
        return f"{x:.3f}"
    return f"{x:.4g}"


_STYLE = {"slower": "bold red", "slower?": "red", "faster": "bold green", "faster?": "green", "same": "dim",
          "same?": "dim", "~": ""}


@bench_app.command("compare")
def bench_compare_cmd(
    old: Annotated[Path, typer.Argument(help="old result (.json) or directory of results, e.g. benchmarks/baseline")],
    new: Annotated[Path, typer.Argument(help="new result (.json) or directory, e.g. benchmarks/results")],
    threshold: Annotated[float, typer.Option(min=0.0, max=10.0, help="relative change that counts, 0.05 = 5 %")] = 0.05,
    all_numbers: Annotated[bool, typer.Option("--all", help="every number, not only timing figures")] = False,
    match: Annotated[str | None, typer.Option(help="only figures matching this regular expression")] = None,
    fail_above: Annotated[float | None, typer.Option(
        help="exit 1 if a figure got worse by more than this ratio (its CI's favourable end when it has one)")] = None,
    bootstrap: Annotated[int, typer.Option(min=100, max=100000, help="bootstrap resamples")] = 1000,
) -> None:
    """Ratios NEW / OLD of every timing figure, with 95 % bootstrap intervals where raw samples are stored."""
    import re

    from cosim.timing.compare import compare_paths

    if match is not None:
        try:
            re.compile(match)
        except re.error as exc:
            raise _fail(f"--match: not a regular expression ({exc})") from None
    try:
        rows, notes = compare_paths(old, new, all_numbers, match, bootstrap)
    except (FileNotFoundError, ValueError) as exc:
        raise _fail(str(exc)) from None
    table = Table(title=f"{new} / {old}", title_justify="left", box=None, pad_edge=False)
    for col, justify in (("figure", "left"), ("old", "right"), ("new", "right"), ("new/old", "right"),
                         ("95 % CI", "right"), ("verdict", "left")):
        table.add_column(col, justify=justify)  # type: ignore[arg-type]
    worst: list[tuple[float, str]] = []
    for r in rows:
        v = r.verdict(threshold)
        ci = f"{r.ci[0]:.3f} – {r.ci[1]:.3f}" if r.ci else "–"
        table.add_row(r.figure, _num(r.old), _num(r.new), f"{r.ratio:.3f}", ci, Text(v, style=_STYLE.get(v, "")))
        worst.append((r.worse_by(), r.figure))
    if rows:
        console.print(table)
    else:
        console.print("no figures in common")
    for note in notes:
        console.print(f"[dim]{note}[/]")
    if fail_above is not None:
        bad = [(w, f) for w, f in worst if w > fail_above]
        if bad:
            err_console.print("worse by more than " + f"{fail_above:.2f}×: "
                              + ", ".join(f"{f} ({w:.2f}×)" for w, f in sorted(bad, reverse=True)), highlight=False)
            raise typer.Exit(1)


@bench_app.command("history")
def bench_history_cmd(
    last: Annotated[int, typer.Option(min=1, help="the last N runs")] = 10,
    figure: Annotated[list[str] | None, typer.Option(help="figures to show (default: all)")] = None,
    history: Annotated[Path, typer.Option(help="history file")] = HISTORY,
) -> None:
    """The headline figures of the last runs of make bench (benchmarks/history.jsonl)."""
    try:
        rows = read_history(history)[-last:]
    except ValueError as exc:
        raise _fail(str(exc)) from None
    if not rows:
        console.print(f"{history}: no runs recorded yet (make bench appends one line per run)")
        return
    names = figure or sorted({k for r in rows for k in r.get("figures", {})})
    table = Table(box=None, pad_edge=False)
    table.add_column("figure")
    for r in rows:
        table.add_column(f"{str(r.get('commit', '?'))[:8]}\n{str(r.get('time_utc', ''))[:10]}", justify="right")
    for n in names:
        table.add_row(n, *(_num(r["figures"][n]) if n in r.get("figures", {}) else "–" for r in rows))
    console.print(table)


@bench_app.command("set-baseline")
def bench_set_baseline_cmd(
    results: Annotated[Path, typer.Option(help="results directory")] = RESULTS,
    baseline: Annotated[Path, typer.Option(help="baseline directory (committed)")] = BASELINE,
    benchmark: Annotated[list[str] | None, typer.Option(help="only these benchmarks (default: every result)")] = None,
) -> None:
    """Copy the current results (make bench) to the committed baseline directory (benchmarks/baseline)."""
    files = sorted(results.glob("*.json"))
    if benchmark:
        missing = [b for b in benchmark if not (results / f"{b}.json").exists()]
        if missing:
            raise _fail(f"{results}: no result for {', '.join(missing)}")
        files = [f for f in files if f.stem in benchmark]
    if not files:
        raise _fail(f"{results}: no results (run make bench first)")
    baseline.mkdir(parents=True, exist_ok=True)
    for f in files:
        shutil.copy2(f, baseline / f.name)
    console.print(f"copied {len(files)} results to {baseline}: {', '.join(f.stem for f in files)}")
