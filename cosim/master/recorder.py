"""Run logs: ``runs/<run_id>/`` with ticks.parquet, events.jsonl and manifest.json (DESIGN.md §3).

Ticks are buffered and written every second of simulated time as a self-contained Parquet part
(``ticks.parts/part-NNNNNN.parquet``), so a hard kill loses at most one second; a clean close merges the parts
into ``ticks.parquet``. Events are appended and flushed line by line. The manifest is written at start
(status "running", so ``cosim status`` can find the run's endpoint) and rewritten at the end.
"""

from __future__ import annotations

import json
import os
import shutil
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from cosim.scheduling import normal_priority_thread

PARTS_DIR = "ticks.parts"


class _Buffer:
    def __init__(self, rows: int, n_float: int, n_int: int, n_bool: int, n_str: int) -> None:
        self.f = np.full((rows, n_float), np.nan)
        self.i = np.zeros((rows, n_int), dtype=np.int64)
        self.b = np.zeros((rows, n_bool), dtype=bool)
        self.s: list[list[str]] = [[] for _ in range(n_str)]
        self.n = 0

    def clear(self) -> None:
        self.f[:] = np.nan
        self.i[:] = 0
        self.b[:] = False
        self.s = [[] for _ in self.s]
        self.n = 0


class TickRecorder:
    """Columnar buffer of fixed-width rows; every ``flush_every`` rows a Parquet part is written.

    Two buffers alternate and the part is written by a background thread, so the control loop never waits
    for compression or the disk (a synchronous flush cost 3–8 ms here, more than a 4 ms tick can absorb).
    """

    def __init__(self, run_dir: Path, float_columns: list[str], int_columns: list[str], bool_columns: list[str],
                 str_columns: list[str], flush_every: int) -> None:
        self.run_dir = run_dir
        self.parts = run_dir / PARTS_DIR
        self.parts.mkdir(parents=True, exist_ok=True)
        self.float_columns, self.int_columns = float_columns, int_columns
        self.bool_columns, self.str_columns = bool_columns, str_columns
        self.flush_every = flush_every
        sizes = (flush_every, len(float_columns), len(int_columns), len(bool_columns), len(str_columns))
        self._buffers = [_Buffer(*sizes), _Buffer(*sizes)]
        self._current = 0
        self._pending: list[Future[None] | None] = [None, None]
        # The writer must not inherit a realtime master's SCHED_FIFO: it would preempt the controllers.
        self._writer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="tick-writer",
                                          initializer=normal_priority_thread)
        self.float_index = {c: k for k, c in enumerate(float_columns)}
        self._part = 0
        self.rows_written = 0
        self._warm_up()

    def _warm_up(self) -> None:
        """The first Parquet write initialises codecs (~200 ms here): pay that before the first tick."""
        tmp = self.parts / ".warm-up.parquet"
        pq.write_table(pa.table({"x": pa.array([0.0])}), tmp, use_dictionary=False, compression="zstd")
        tmp.unlink()

    def row(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Views of the next row (floats prefilled with NaN, ints and bools zero) to fill in place."""
        buf = self._buffers[self._current]
        return buf.f[buf.n], buf.i[buf.n], buf.b[buf.n]

    def commit(self, strings: list[str]) -> None:
        buf = self._buffers[self._current]
        for col, s in zip(buf.s, strings):
            col.append(s)
        buf.n += 1
        if buf.n == self.flush_every:
            self.flush()

    def flush(self) -> None:
        """Hand the current buffer to the writer thread and continue in the other one."""
        k = self._current
        if self._buffers[k].n == 0:
            return
        self._pending[k] = self._writer.submit(self._write_part, self._buffers[k], self._part)
        self._part += 1
        self._current = 1 - k
        pending = self._pending[self._current]
        if pending is not None:
            pending.result()  # written a whole flush period ago; re-raises a write error here
            self._pending[self._current] = None

    def _write_part(self, buf: _Buffer, part: int) -> None:
        n = buf.n
        arrays = [pa.array(buf.i[:n, k]) for k in range(len(self.int_columns))]
        arrays += [pa.array(buf.f[:n, k]) for k in range(len(self.float_columns))]
        arrays += [pa.array(buf.b[:n, k]) for k in range(len(self.bool_columns))]
        arrays += [pa.array(col) for col in buf.s]
        names = self.int_columns + self.float_columns + self.bool_columns + self.str_columns
        table = pa.Table.from_arrays(arrays, names=names)
        tmp = self.parts / f".part-{part:06d}.parquet.tmp"
        pq.write_table(table, tmp, use_dictionary=False, compression="zstd")
        os.replace(tmp, self.parts / f"part-{part:06d}.parquet")  # a part is either whole or absent
        self.rows_written += n
        buf.clear()

    def close(self) -> Path:
        """Flush, wait for the writer and merge the parts into ticks.parquet (then remove the parts)."""
        self.flush()
        self._writer.shutdown(wait=True)
        for pending in self._pending:
            if pending is not None:
                pending.result()
        out = self.run_dir / "ticks.parquet"
        parts = sorted(self.parts.glob("part-*.parquet"))
        if parts:
            tmp = out.with_suffix(".parquet.tmp")
            with pq.ParquetWriter(tmp, pq.read_schema(parts[0]), use_dictionary=False, compression="zstd") as w:
                for part in parts:
                    w.write_table(pq.read_table(part))
            os.replace(tmp, out)
        shutil.rmtree(self.parts, ignore_errors=True)
        return out


def load_ticks(run_dir: str | Path) -> Any:
    """The run's ticks as a pandas DataFrame, from ticks.parquet or, after a hard kill, from its parts."""
    import pandas as pd

    run_dir = Path(run_dir)
    merged = run_dir / "ticks.parquet"
    if merged.exists():
        return pd.read_parquet(merged)
    parts = sorted((run_dir / PARTS_DIR).glob("part-*.parquet"))
    if not parts:
        raise FileNotFoundError(f"{run_dir}: no ticks.parquet and no parts: not a run directory?")
    return pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True)


class EventLog:
    """events.jsonl: one JSON object per line, flushed immediately (events are rare and precious)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file = path.open("a", encoding="utf-8")
        self.count = 0

    def write(self, kind: str, **fields: Any) -> dict[str, Any]:
        record = {"event": kind, **fields}
        self._file.write(json.dumps(record, default=_jsonable) + "\n")
        self._file.flush()
        self.count += 1
        return record

    def close(self) -> None:
        self._file.close()


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON serialisable: {type(x)}")


def write_manifest(run_dir: Path, manifest: dict[str, Any]) -> Path:
    path = run_dir / "manifest.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(manifest, indent=2, default=_jsonable) + "\n")
    os.replace(tmp, path)
    return path
