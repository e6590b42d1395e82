"""Reading a run directory back: ticks (with units), events and manifest, in one call."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from cosim.log import parts
from cosim.log.columns import descriptions, units


@dataclass
class Run:
    """One run's log. ``ticks``: one row per tick (``ticks.attrs["units"]`` holds the units too);
    ``units`` / ``descriptions``: column -> unit / description; ``events``: events.jsonl, one row per event
    (non-finite values are null/NaN, see ``null_reasons``); ``manifest``: manifest.json as a dict."""

    path: Path
    ticks: pd.DataFrame
    events: pd.DataFrame
    manifest: dict[str, Any]
    units: dict[str, str] = field(default_factory=dict)
    descriptions: dict[str, str] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        """Whether ticks.parquet was written (a run killed hard is read from its raw parts instead)."""
        return (self.path / "ticks.parquet").exists()


def tick_table(run_dir: str | Path, columns: list[str] | None = None) -> pa.Table:
    """The ticks as an Arrow table (field metadata: unit, description), from ticks.parquet or, after a hard
    kill or an I/O error, from the raw parts written until then."""
    run_dir = Path(run_dir)
    merged = run_dir / "ticks.parquet"
    if merged.exists():
        return pq.read_table(merged, columns=columns)
    found = list(parts.tables(run_dir / parts.PARTS_DIR))
    if not found:
        raise FileNotFoundError(f"{run_dir}: no ticks.parquet and no parts: not a run directory?")
    table = pa.concat_tables(found)
    return table.select(columns) if columns is not None else table


def column_names(run_dir: str | Path) -> list[str]:
    """The run's tick columns, from ticks.parquet's footer or the parts' schema, without reading any ticks."""
    run_dir = Path(run_dir)
    merged = run_dir / "ticks.parquet"
    if merged.exists():
        return list(pq.read_schema(merged).names)
    return _part_names(run_dir)


def _part_names(run_dir: Path) -> list[str]:
    schema = run_dir / parts.PARTS_DIR / "schema.json"
    if not schema.exists():
        return []
    names = json.loads(schema.read_text())
    return [*names["int"], *names["float"], *names["bool"], *names["str"]]


def read_events(run_dir: str | Path) -> list[dict[str, Any]]:
    """events.jsonl as a list of dicts (a torn last line after a hard kill is skipped)."""
    path = Path(run_dir) / "events.jsonl"
    if not path.exists():
        return []
    lines = path.read_text(encoding="utf-8").splitlines()
    out = []
    for k, line in enumerate(lines):
        try:
            out.append(json.loads(line))  # tolerant: logs from before strict JSON had NaN
        except ValueError:
            if k != len(lines) - 1:
                raise ValueError(f"{path}:{k + 1}: not a JSON object") from None
    return out


def read_run(run_dir: str | Path, columns: list[str] | None = None) -> Run:
    """Read ``runs/<run_id>/``: ticks, units, descriptions, events and manifest (DESIGN.md §3).

    >>> run = read_run("runs/20260101-120000-demo-abc123")       # doctest: +SKIP
    >>> run.ticks[["t", "px", "true_px"]]; run.units["px"]        # 'm'
    >>> run.events[run.events.event == "swap"]; run.manifest["status"]

    ``columns`` reads only those tick columns (a long run's full table is large).
    """
    run_dir = Path(run_dir)
    table = tick_table(run_dir, columns)
    ticks = table.to_pandas()
    unit_map, description_map = units(table.schema), descriptions(table.schema)
    ticks.attrs["units"] = unit_map
    manifest_path = run_dir / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    events = pd.DataFrame(read_events(run_dir))
    return Run(run_dir, ticks, events, manifest, unit_map, description_map)
