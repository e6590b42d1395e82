"""Run a whole sweep: skip finished variants, run the rest on an engine, write the table and the plots.

``<out>/`` (default ``sweeps/<name>/``) receives ``runs/<run_id>/`` (each run's log), ``results/<key>.json``
(one record per variant: the resume state), ``sweep.json`` (the variants and their parameters),
``results.parquet`` (the table) and ``plots/*.png``. A second invocation with the same sweep file and ``out``
runs only the variants that have not completed (failed ones are retried).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from cosim.sweep.engines import run_engine
from cosim.sweep.results import TABLE, ResultStore, build_table, plot_summary, variants_manifest, write_table
from cosim.sweep.runner import COMPLETED
from cosim.sweep.variants import Sweep

#: ``progress(row, done, total)`` after each run of this invocation.
Progress = Callable[[dict[str, Any], int, int], None]


@dataclass
class SweepResult:
    out_dir: Path
    table: pd.DataFrame
    table_path: Path
    plots: list[Path]
    ran: int  # runs flown by this invocation
    skipped: int  # variants already completed before it
    failed: list[dict[str, Any]] = field(default_factory=list)  # rows (of this invocation) that did not complete

    @property
    def ok(self) -> bool:
        return not self.failed and bool((self.table["status"] == COMPLETED).all())


def default_out(sweep: Sweep) -> Path:
    return Path("sweeps") / sweep.name


def run_sweep(sweep: Sweep, out: Path | None = None, engine: str = "local", workers: int | None = None,
              address: str | None = None, progress: Progress | None = None, plots: bool = True) -> SweepResult:
    """Fly every variant not yet completed under ``out`` and aggregate all of them (see the module doc)."""
    out_dir = Path(out) if out is not None else default_out(sweep)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "sweep.json").write_text(json.dumps(variants_manifest(sweep), indent=1, default=str) + "\n")
    store = ResultStore(out_dir)
    todo = [v for v in sweep.variants if not store.finished(v.key)]
    skipped = len(sweep.variants) - len(todo)
    failed: list[dict[str, Any]] = []
    done = 0

    def on_result(row: dict[str, Any]) -> None:
        nonlocal done
        done += 1
        store.save(row)
        if row.get("status") != COMPLETED:
            failed.append(row)
        if progress is not None:
            progress(row, done, len(todo))

    try:
        run_engine(engine, todo, str(out_dir.resolve()), workers, address, on_result)
    finally:  # an interrupted sweep still leaves the table of what finished
        table = build_table(sweep, [store.load(v.key) for v in sweep.variants])
        table_path = write_table(table, out_dir / TABLE)
    figures = plot_summary(table, sweep, out_dir) if plots else []
    failed.sort(key=lambda r: r.get("index", 0))
    return SweepResult(out_dir=out_dir, table=table, table_path=table_path, plots=figures, ran=done,
                       skipped=skipped, failed=failed)
