"""The raw tick parts written while a run flies, and their streaming conversion into ticks.parquet.

A part is one flush of the recorder (``ticks.parts/part-NNNNNN.*``): the float, int and bool blocks as native
arrays (``.f64``, ``.i64``, ``.bool``), the string columns as tab-separated lines (``.rows``, written last and
renamed into place, so a part without its ``.rows`` file does not exist), described by ``schema.json``.
Raw, not Parquet, while the loop runs: encoding Parquet in the master's process cost the realtime loop a
missed deadline at every flush (Arrow's and jemalloc's threads, the GIL); a raw part is four plain writes.
The conversion reads one part at a time and appends row groups, so its memory does not grow with the run.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from cosim.log.columns import SCHEMA_VERSION, Described, UndescribedColumnError, tick_schema

PARTS_DIR = "ticks.parts"
PART_SUFFIXES = (".f64", ".i64", ".bool", ".rows.tmp", ".rows")
#: Rows per Parquet row group of ticks.parquet (about 10 MB of Arrow data at the demo's width, 40 s at 4 ms).
ROWS_PER_GROUP = 10_000


def write_schema(parts: Path, columns: dict[str, list[str]], described: Described | None = None) -> None:
    """schema.json: the column names per block (and a plant's own column units), what reading the parts needs
    after a hard kill."""
    (parts / "schema.json").write_text(json.dumps({**columns, "described": described or {},
                                                   "schema_version": SCHEMA_VERSION}))


def write_part(stem: Path, floats: np.ndarray, ints: np.ndarray, bools: np.ndarray, strings: list[list[str]]) -> None:
    """One part: the three blocks, then the rows file under a temporary name, renamed last."""
    for suffix, block in ((".f64", floats), (".i64", ints), (".bool", bools)):
        with stem.with_suffix(suffix).open("wb") as f:  # not ndarray.tofile: its OSError has no errno
            f.write(np.ascontiguousarray(block).data)
    rows = stem.with_suffix(".rows.tmp")
    rows.write_text("\n".join("\t".join(row) for row in zip(*strings, strict=True)))
    os.replace(rows, stem.with_suffix(".rows"))


def remove_part(stem: Path) -> None:
    """Remove what a failed write left of a part (incomplete, and space a full disk needs back)."""
    for suffix in PART_SUFFIXES:
        with contextlib.suppress(OSError):
            stem.with_suffix(suffix).unlink(missing_ok=True)


def _schema(parts: Path) -> tuple[dict[str, list[str]], pa.Schema | None] | None:
    schema_file = parts / "schema.json"
    if not schema_file.exists():
        return None
    names = json.loads(schema_file.read_text())
    try:
        described = {k: (v[0], v[1]) for k, v in names.get("described", {}).items()}
        return names, tick_schema(names["int"], names["float"], names["bool"], names["str"], described)
    except UndescribedColumnError:  # a log from before a column got its description: plain columns
        return names, None


def tables(parts: Path) -> Iterator[pa.Table]:
    """The raw parts of a run, in order, as Arrow tables (columns: ints, floats, bools, strings)."""
    found = _schema(parts)
    if found is None:
        return
    names, schema = found
    for rows in sorted(parts.glob("part-*.rows")):
        yield _read_part(rows, names, schema)


def _read_part(rows: Path, names: dict[str, list[str]], schema: pa.Schema | None) -> pa.Table:
    stem = rows.with_suffix("")
    floats = np.fromfile(stem.with_suffix(".f64"), dtype=np.float64)
    n = floats.size // max(1, len(names["float"]))
    blocks = {"float": floats, "int": np.fromfile(stem.with_suffix(".i64"), dtype=np.int64),
              "bool": np.fromfile(stem.with_suffix(".bool"), dtype=bool)}
    arrays: list[Any] = []
    columns: list[str] = []
    for kind in ("int", "float", "bool"):
        cols = names[kind]
        block = blocks[kind].reshape(n, len(cols))
        arrays += [pa.array(block[:, k]) for k in range(len(cols))]
        columns += cols
    fields = [line.split("\t") for line in rows.read_text().split("\n")] if n else []
    arrays += [pa.array([f[k] for f in fields], type=pa.string()) for k in range(len(names["str"]))]
    columns += names["str"]
    if schema is None:
        return pa.Table.from_arrays(arrays, names=columns)
    return pa.Table.from_arrays(arrays, schema=schema)


def convert(parts: Path, out: Path, rows_per_group: int = ROWS_PER_GROUP) -> int:
    """Stream the parts into ``out`` (Parquet, zstd) one part at a time; returns the rows written.

    Written under a temporary name and renamed, so ``out`` is either absent or complete; on an error the
    temporary file is removed and the parts stay (still readable by :func:`tables`).
    """
    found = _schema(parts)
    if found is None or not any(parts.glob("part-*.rows")):
        return 0
    tmp = out.with_suffix(out.suffix + ".tmp")
    rows = 0
    try:
        with _writer(tmp, found[1], parts) as writer:
            pending: list[pa.Table] = []
            for table in tables(parts):
                pending.append(table)
                if sum(t.num_rows for t in pending) >= rows_per_group:
                    writer.write_table(pa.concat_tables(pending))
                    rows += sum(t.num_rows for t in pending)
                    pending = []
            if pending:
                writer.write_table(pa.concat_tables(pending))
                rows += sum(t.num_rows for t in pending)
        os.replace(tmp, out)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise
    return rows


def _writer(tmp: Path, schema: pa.Schema | None, parts: Path) -> pq.ParquetWriter:
    if schema is None:
        schema = next(tables(parts)).schema
    return pq.ParquetWriter(tmp, schema, use_dictionary=False, compression="zstd")
