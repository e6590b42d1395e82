"""Run logs: ``runs/<run_id>/`` with ticks.parquet, events.jsonl and manifest.json (DESIGN.md §3).

Ticks are buffered and written every second of simulated time as a raw part (``ticks.parts/part-NNNNNN.*``:
the float, int and bool blocks as native arrays, the string columns as tab-separated lines, described by
``ticks.parts/schema.json``), so a hard kill loses at most one second; a clean close converts the parts into
``ticks.parquet``. Raw, not Parquet, while the loop runs: encoding Parquet in the master's process cost the
realtime loop a missed deadline at every flush (Arrow's and jemalloc's threads, the GIL: 11 of 11 misses in a
30 s run fell on flush ticks, none without flushing); a raw part is four plain writes. Events are appended and
flushed line by line. The manifest is written at start (status "running", so ``cosim status`` can find the
run's endpoint) and rewritten at the end.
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

from cosim.scheduling import background_priority_thread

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
        # Under a realtime master's SCHED_FIFO the writer runs just below the loop (cosim/scheduling.py).
        self._writer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="tick-writer",
                                          initializer=background_priority_thread)
        self.float_index = {c: k for k, c in enumerate(float_columns)}
        self._part = 0
        self.rows_written = 0
        self._warm_up()

    def _warm_up(self) -> None:
        """Write the parts' schema (what load_ticks needs after a hard kill) before the first tick."""
        schema = {"float": self.float_columns, "int": self.int_columns, "bool": self.bool_columns,
                  "str": self.str_columns}
        (self.parts / "schema.json").write_text(json.dumps(schema))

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
        stem = self.parts / f"part-{part:06d}"
        for suffix, block in ((".f64", buf.f[:n]), (".i64", buf.i[:n]), (".bool", buf.b[:n])):
            np.ascontiguousarray(block).tofile(stem.with_suffix(suffix))
        rows = stem.with_suffix(".rows.tmp")
        rows.write_text("\n".join("\t".join(row) for row in zip(*buf.s, strict=True)))
        os.replace(rows, stem.with_suffix(".rows"))  # last: a part without its .rows file does not exist
        self.rows_written += n
        buf.clear()

    def close(self) -> Path:
        """Flush, wait for the writer and convert the parts into ticks.parquet (then remove the parts)."""
        self.flush()
        self._writer.shutdown(wait=True)
        for pending in self._pending:
            if pending is not None:
                pending.result()
        out = self.run_dir / "ticks.parquet"
        tables = list(_raw_tables(self.parts))
        if tables:
            tmp = out.with_suffix(".parquet.tmp")
            with pq.ParquetWriter(tmp, tables[0].schema, use_dictionary=False, compression="zstd") as w:
                for table in tables:
                    w.write_table(table)
            os.replace(tmp, out)
        shutil.rmtree(self.parts, ignore_errors=True)
        return out


def _raw_tables(parts: Path) -> Any:
    """The raw parts of a run, in order, as Arrow tables (columns: ints, floats, bools, strings)."""
    schema_file = parts / "schema.json"
    if not schema_file.exists():
        return
    schema = json.loads(schema_file.read_text())
    for rows in sorted(parts.glob("part-*.rows")):
        stem = rows.with_suffix("")
        floats = np.fromfile(stem.with_suffix(".f64"), dtype=np.float64)
        n = floats.size // max(1, len(schema["float"]))
        blocks = {"float": floats, "int": np.fromfile(stem.with_suffix(".i64"), dtype=np.int64),
                  "bool": np.fromfile(stem.with_suffix(".bool"), dtype=bool)}
        arrays, names = [], []
        for kind in ("int", "float", "bool"):
            cols = schema[kind]
            block = blocks[kind].reshape(n, len(cols))
            arrays += [pa.array(block[:, k]) for k in range(len(cols))]
            names += cols
        fields = [line.split("\t") for line in rows.read_text().split("\n")] if n else []
        arrays += [pa.array([f[k] for f in fields], type=pa.string()) for k in range(len(schema["str"]))]
        names += schema["str"]
        yield pa.Table.from_arrays(arrays, names=names)


def load_ticks(run_dir: str | Path) -> Any:
    """The run's ticks as a pandas DataFrame, from ticks.parquet or, after a hard kill, from its parts."""
    import pandas as pd

    run_dir = Path(run_dir)
    merged = run_dir / "ticks.parquet"
    if merged.exists():
        return pd.read_parquet(merged)
    tables = list(_raw_tables(run_dir / PARTS_DIR))
    if not tables:
        raise FileNotFoundError(f"{run_dir}: no ticks.parquet and no parts: not a run directory?")
    return pa.concat_tables(tables).to_pandas()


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
