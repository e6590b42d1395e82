"""Run logs: ``runs/<run_id>/`` with ticks.parquet, events.jsonl and manifest.json (DESIGN.md §3).

Ticks are buffered and written every second of simulated time as a raw part (format: ``cosim/log/parts.py``)
by a background thread, so a hard kill loses at most one second and the loop never waits for the disk; a clean
close streams the parts into ``ticks.parquet`` (row groups appended part by part: memory does not grow with the
run), every column with its unit and description (``cosim/log/columns.py``). Events are appended and flushed
line by line, as strict JSON. The manifest is written at start (status "running", so ``cosim status`` can find
the run's endpoint) and rewritten at the end.

Any failed write (full disk, file size limit, read-only or vanished directory) raises :class:`RecordingError`
promptly — a failure in the writer thread on the next ``commit`` — so the run can end as ``io_error`` with
everything written before the failure still readable (the parts written so far, the events up to there).
"""

from __future__ import annotations

import contextlib
import os
import queue
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from cosim.log import parts as raw
from cosim.log import strict_json
from cosim.log.columns import SCHEMA_VERSION, Described, tick_schema
from cosim.log.events import EventKind
from cosim.log.reader import tick_table
from cosim.scheduling import background_priority_thread

PARTS_DIR = raw.PARTS_DIR
#: Buffers the writer may fall behind by before ``flush`` waits (each one second of ticks): a disk stalled
#: for this long costs the loop a wait rather than unbounded memory.
MAX_BUFFERS = 8


class RecordingError(OSError):
    """Writing the run log failed (errno and filename of the cause); the run ends as ``io_error``."""

    def __init__(self, what: str, cause: OSError) -> None:
        super().__init__(cause.errno, f"cannot write the run log ({what}): {cause.strerror or cause}",
                         cause.filename)
        self.failed_at = time.time()  # wall clock of the failed write (how fast the run then ended)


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
    """Columnar buffer of fixed-width rows; every ``flush_every`` rows a raw part is written.

    Buffers come from a small pool and the part is written by a background thread, so the control loop never
    waits for the disk (a synchronous flush cost 3–8 ms here, more than a 4 ms tick can absorb).
    """

    def __init__(self, run_dir: Path, float_columns: list[str], int_columns: list[str], bool_columns: list[str],
                 str_columns: list[str], flush_every: int, described: Described | None = None) -> None:
        """``described``: unit and description of columns the schema (cosim/log/columns.py) does not know, such
        as a foreign plant's recorded outputs; any other unknown column is refused."""
        self.run_dir = run_dir
        self.parts = run_dir / PARTS_DIR
        self.float_columns, self.int_columns = float_columns, int_columns
        self.bool_columns, self.str_columns = bool_columns, str_columns
        tick_schema(int_columns, float_columns, bool_columns, str_columns, described)  # all described, or raise
        self.flush_every = flush_every
        self._sizes = (flush_every, len(float_columns), len(int_columns), len(bool_columns), len(str_columns))
        self._buffer = _Buffer(*self._sizes)
        self._free: queue.SimpleQueue[_Buffer] = queue.SimpleQueue()
        self.buffers = 1
        self._error: RecordingError | None = None
        self._raised = False
        self._lock = threading.Lock()
        # Under a realtime master's SCHED_FIFO the writer runs just below the loop (cosim/scheduling.py).
        self._writer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="tick-writer",
                                          initializer=background_priority_thread)
        self.float_index = {c: k for k, c in enumerate(float_columns)}
        self._part = 0
        self.rows_written = 0
        try:
            self.parts.mkdir(parents=True, exist_ok=True)
            raw.write_schema(self.parts, {"float": float_columns, "int": int_columns, "bool": bool_columns,
                                          "str": str_columns}, described)
        except OSError as exc:
            raise RecordingError("ticks.parts/schema.json", exc) from exc

    def row(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Views of the next row (floats prefilled with NaN, ints and bools zero) to fill in place."""
        buf = self._buffer
        return buf.f[buf.n], buf.i[buf.n], buf.b[buf.n]

    def commit(self, strings: list[str]) -> None:
        """Close the row; raises :class:`RecordingError` once the writer thread has failed."""
        if self._error is not None and not self._raised:
            self._raise()
        buf = self._buffer
        for col, s in zip(buf.s, strings):
            col.append(s)
        buf.n += 1
        if buf.n == self.flush_every:
            self.flush()

    def _raise(self) -> None:
        assert self._error is not None
        self._raised = True
        raise self._error

    def flush(self) -> None:
        """Hand the current buffer to the writer thread and continue in a free one (a new one if none is)."""
        buf = self._buffer
        if buf.n == 0:
            return
        self._writer.submit(self._write_part, buf, self._part)
        self._part += 1
        try:
            self._buffer = self._free.get_nowait()
        except queue.Empty:
            if self.buffers < MAX_BUFFERS:
                self.buffers += 1
                self._buffer = _Buffer(*self._sizes)
            else:
                self._buffer = self._free.get()

    def _write_part(self, buf: _Buffer, part: int) -> None:
        """In the writer thread. After a failure nothing more is written: the parts on disk stay a prefix."""
        stem = self.parts / f"part-{part:06d}"
        try:
            if self._error is None:
                n = buf.n
                raw.write_part(stem, buf.f[:n], buf.i[:n], buf.b[:n], buf.s)
                self.rows_written += n
        except OSError as exc:
            with self._lock:
                self._error = RecordingError(f"{PARTS_DIR}/{stem.name}", exc)
            raw.remove_part(stem)  # incomplete; and a full disk needs the space for the manifest
        finally:
            buf.clear()
            self._free.put(buf)

    @property
    def failed(self) -> bool:
        return self._error is not None

    def close(self) -> Path:
        """Flush, wait for the writer and stream the parts into ticks.parquet (then remove the parts).

        After a write error the parts are kept as they are (readable with :func:`load_ticks`) and the parts
        directory is returned; an error not yet raised (in the last flush, or converting) raises here.
        """
        if self._error is None:
            self.flush()
        self._writer.shutdown(wait=True)
        if self._error is not None:
            if not self._raised:
                self._raise()
            return self.parts
        out = self.run_dir / "ticks.parquet"
        try:
            raw.convert(self.parts, out)
        except OSError as exc:
            self._error = RecordingError("ticks.parquet", exc)
            self._raise()
        for path in self.parts.iterdir():
            path.unlink(missing_ok=True)
        os.rmdir(self.parts)
        return out


def load_ticks(run_dir: str | Path, columns: list[str] | None = None) -> Any:
    """The run's ticks as a pandas DataFrame, from ticks.parquet or, after a hard kill, from its parts.

    ``columns`` reads only those (a long run's whole table is large); units: :func:`cosim.log.read_run`.
    """
    return tick_table(run_dir, columns).to_pandas()


class EventLog:
    """events.jsonl: one strict-JSON object per line, flushed immediately (events are rare and precious).

    A failed write raises :class:`RecordingError` once; later writes to the broken (or closed) log are dropped
    (counted in ``dropped``), so ending the run after the error does not fail again on its own events.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file = path.open("a", encoding="utf-8")
        self.count = 0
        self.dropped = 0
        self._broken = False

    def write(self, kind: EventKind, **fields: Any) -> dict[str, Any]:
        record = {"event": str(kind), **fields}
        if self._broken:
            self.dropped += 1
            return record
        line = strict_json.dumps(record) + "\n"
        try:
            self._file.write(line)
            self._file.flush()
        except OSError as exc:
            self._broken = True
            self.dropped += 1
            raise RecordingError(self.path.name, exc) from exc
        self.count += 1
        return record

    def close(self) -> None:
        was_broken, self._broken = self._broken, True  # closed: later writes are dropped, not a ValueError
        try:
            self._file.close()
        except OSError as exc:
            if not was_broken:
                raise RecordingError(self.path.name, exc) from exc


def write_manifest(run_dir: Path, manifest: dict[str, Any]) -> Path:
    """manifest.json (strict JSON, with ``schema_version``), replaced atomically."""
    path = run_dir / "manifest.json"
    tmp = path.with_suffix(".json.tmp")
    text = strict_json.dumps({"schema_version": SCHEMA_VERSION, **manifest}, indent=2) + "\n"
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise RecordingError("manifest.json", exc) from exc
    return path
