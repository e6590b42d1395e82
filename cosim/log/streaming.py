"""A run's ticks read a few whole columns at a time, for the statistics printed after a run.

What ``cosim run`` prints after a run (the summary table, the story) must not hold a long run's tick log in
memory (the process's peak RSS for a 600 s run within 10 % of a 60 s run's). The log has ~100 columns;
a statistic needs a handful, and one float64 column of a 600 s run at 250 Hz is 150 000 rows, 1.2 MB. So
:class:`TickSource` reads just the columns asked for, whole, from ticks.parquet, from the raw parts of a run
killed hard, or from a DataFrame already in memory (the report's); the medians and percentiles are then numpy's
own over the whole arrays, exact by construction, with no bookkeeping across batches. events.jsonl is read
line by line, keeping just the events a reader asks for (:func:`read_events`).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq


class TickSource:
    """The ticks of one run, read on demand; ``columns`` and ``len()`` come from the footer or the parts'
    schema. Built from a run directory, or from a DataFrame (then columns are its own arrays)."""

    def __init__(self, run_dir: Path | None = None, frame: Any = None, columns: list[str] | None = None) -> None:
        from cosim.log import column_names, parts

        if frame is None and run_dir is not None and not (run_dir / "ticks.parquet").exists() \
                and not any((run_dir / parts.PARTS_DIR).glob("part-*.rows")):
            raise FileNotFoundError(f"{run_dir}: no ticks.parquet and no parts: not a run directory?")
        self.run_dir, self.frame = run_dir, frame
        names = list(frame.columns) if frame is not None else column_names(run_dir) if run_dir else []
        self.columns = [c for c in names if columns is None or c in columns]
        self._rows: int | None = len(frame) if frame is not None else None
        if frame is None and run_dir is not None and (run_dir / "ticks.parquet").exists():
            self._rows = _open(run_dir / "ticks.parquet").metadata.num_rows  # reads the footer: corrupt?

    def __len__(self) -> int:
        if self._rows is None:
            self._rows = sum(len(v) for v in self.read(self.columns[:1]).values())
        return self._rows

    def read(self, columns: Sequence[str]) -> dict[str, np.ndarray]:
        """Those of ``columns`` the log has, whole, as numpy arrays; strings as object arrays (from a file: a
        handful of shared ``str`` objects, not one per row). ticks.parquet is read a row group at a time into
        arrays of the final size: a whole-column Arrow read plus its numpy copy raised the peak RSS of a 600 s
        run's summary and story by 8 MB more (+38 MB against +29 MB, the process's imports included)."""
        names = [c for c in dict.fromkeys(columns) if c in self.columns]
        if self.frame is not None:
            return {c: _frame_numpy(self.frame[c]) for c in names}
        assert self.run_dir is not None
        merged = self.run_dir / "ticks.parquet"
        if merged.exists():
            pf = _open(merged)
            groups = (pf.read_row_group(i, columns=names, use_threads=False) for i in range(pf.num_row_groups))
            return _filled(groups, names, len(self))
        from cosim.log import parts

        pieces = [t.select(names) for t in parts.tables(self.run_dir / parts.PARTS_DIR)]  # a run killed hard
        return _filled(pieces, names, sum(t.num_rows for t in pieces))

    def column(self, name: str) -> np.ndarray:
        """One column, whole (KeyError if the log lacks it)."""
        return self.read([name])[name]


def _filled(tables: Iterable[pa.Table], names: list[str], rows: int) -> dict[str, np.ndarray]:
    """The tables' columns, one after the other, copied into one numpy array per column."""
    out: dict[str, np.ndarray] = {}
    at = 0
    for table in tables:
        for c in names:
            v = _numpy(table.column(c))
            if c not in out:
                out[c] = np.empty(rows, dtype=v.dtype)
            out[c][at:at + len(v)] = v
        at += table.num_rows
    return {c: out[c][:at] if c in out else np.zeros(0) for c in names}


def _open(path: Path) -> pq.ParquetFile:
    """Without pre-buffering or reader threads, which kept tens of MB more resident after reading a long log.
    ``active`` as a dictionary: a handful of names instead of a Python string per row."""
    plain = pq.ParquetFile(path, pre_buffer=False)
    if "active" not in plain.schema_arrow.names:
        return plain
    return pq.ParquetFile(path, pre_buffer=False, read_dictionary=["active"], metadata=plain.metadata)


def _numpy(col: pa.ChunkedArray) -> np.ndarray:
    """An Arrow column as numpy: strings dictionary-decoded chunk by chunk (chunks may differ in dictionary), so
    each row points at one of a few names (None for a null)."""
    if not (pa.types.is_dictionary(col.type) or pa.types.is_string(col.type) or pa.types.is_large_string(col.type)):
        return np.asarray(col.to_numpy())
    out = []
    for chunk in col.chunks:
        coded = chunk if pa.types.is_dictionary(chunk.type) else chunk.dictionary_encode()
        names = np.asarray([*coded.dictionary.to_pylist(), None], dtype=object)
        out.append(names[coded.indices.fill_null(len(names) - 1).to_numpy(zero_copy_only=False)])
    return np.concatenate(out) if out else np.zeros(0, dtype=object)


def _frame_numpy(series: Any) -> np.ndarray:
    values = series.to_numpy()
    return values.astype(str).astype(object) if values.dtype.kind in "OSU" else values


def as_source(ticks: Any) -> TickSource:
    """A TickSource as it is, a DataFrame wrapped in one."""
    return ticks if isinstance(ticks, TickSource) else TickSource(frame=ticks)


class EventLogError(ValueError):
    """A line of events.jsonl that is not JSON, with another line after it (so not a torn end)."""


def read_events(path: Path, keep: Callable[[dict[str, Any]], bool] | None = None,
                held_out: dict[str, int] | None = None) -> list[dict[str, Any]]:
    """events.jsonl, line by line (a long run's per-tick overrun events are megabytes), those ``keep`` accepts
    (the others counted per kind in ``held_out``); none for a missing file. A torn last line (hard kill
    mid-write) is dropped; any other bad line raises :class:`EventLogError`; OSError, UnicodeDecodeError pass."""
    if not path.exists():
        return []
    events: list[dict[str, Any]] = []
    bad: int | None = None
    with path.open(encoding="utf-8") as f:
        for k, line in enumerate(f, 1):
            if bad is not None:  # a bad line with another after it: not a torn end
                raise EventLogError(f"line {bad}: not JSON")
            if not line.strip():
                continue
            try:
                ev = json.loads(line)
            except ValueError:
                bad = k
                continue
            if isinstance(ev, dict) and (keep is None or keep(ev)):
                events.append(ev)
            elif isinstance(ev, dict) and held_out is not None:
                held_out[str(ev.get("event"))] = held_out.get(str(ev.get("event")), 0) + 1
    return events
