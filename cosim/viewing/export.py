"""A run directory as one MCAP file (``RUN/run.mcap``), written in bounded memory.

ticks.parquet is read one row group (about a second of ticks) at a time and events.jsonl one line at a time,
the events of a block logged before its ticks, so the process's memory does not grow with the run's length.
The file is chunked and zstd-compressed by the Foxglove SDK's writer; its channels are those of
:class:`cosim.viewing.views.RunViews`. Besides the messages: one metadata record ``manifest`` (every top-level
key of manifest.json, its value as JSON), one ``columns`` (column -> "unit | description"), and the attachments
``manifest.json`` (the file as it is), ``scenario.json`` (the resolved scenario) and the scenario's own file
when it still exists.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import foxglove
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from cosim.config.errors import ConfigError
from cosim.log import parts
from cosim.log.columns import descriptions, units
from cosim.viewing.tickproto import proto_type
from cosim.viewing.views import RATE_HZ, RunViews

MCAP_NAME = "run.mcap"


def _kind(t: pa.DataType) -> str:
    if pa.types.is_floating(t):
        return "f"
    if pa.types.is_integer(t):
        return "i"
    if pa.types.is_boolean(t):
        return "b"
    return "O"


def _manifest(run_dir: Path) -> dict[str, Any]:
    path = run_dir / "manifest.json"
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError("not a run directory (no manifest.json)", path=run_dir) from None
    except (OSError, ValueError) as exc:
        raise ConfigError(f"unreadable manifest ({exc})", path=path) from None
    if not isinstance(manifest, dict) or "run_id" not in manifest:
        raise ConfigError("not a run manifest (no run_id)", path=path)
    return manifest


def _blocks(run_dir: Path) -> tuple[pa.Schema, Iterator[pa.Table]]:
    """The tick schema and the ticks a row group (or a raw part, after a hard kill) at a time."""
    merged = run_dir / "ticks.parquet"
    if merged.exists():
        try:
            pf = pq.ParquetFile(merged, pre_buffer=False)
        except (OSError, pa.ArrowException) as exc:
            raise ConfigError(f"unreadable tick log ({exc})", path=merged) from None
        return pf.schema_arrow, (pf.read_row_group(i, use_threads=False) for i in range(pf.num_row_groups))
    found = parts.tables(run_dir / parts.PARTS_DIR)
    first = next(found, None)
    if first is None:
        raise ConfigError("no ticks.parquet and no parts: not a run directory", path=run_dir)

    def chained() -> Iterator[pa.Table]:
        yield first
        yield from found

    return first.schema, chained()


def _events(run_dir: Path) -> Iterator[dict[str, Any]]:
    path = run_dir / "events.jsonl"
    if not path.exists():
        return
    with path.open(encoding="utf-8") as f:
        for line in f:
            try:
                record = json.loads(line)
            except ValueError:
                continue  # a torn last line after a hard kill
            if isinstance(record, dict):
                yield record


def _columns(table: pa.Table) -> dict[str, np.ndarray]:
    out = {}
    for name, col in zip(table.column_names, table.columns):
        kind = _kind(col.type)
        out[name] = col.to_numpy(zero_copy_only=False) if kind != "O" else np.asarray(col.to_pylist(), dtype=object)
    return out


def _metadata(writer: Any, run_dir: Path, manifest: dict[str, Any], schema: pa.Schema, ns: int) -> None:
    writer.write_metadata("manifest", {k: json.dumps(v) for k, v in manifest.items()})
    unit_map, text = units(schema), descriptions(schema)
    writer.write_metadata("columns", {c: f"{unit_map.get(c, '')} | {text.get(c, '')}" for c in schema.names})
    writer.attach(log_time=ns, create_time=ns, name="manifest.json", media_type="application/json",
                  data=(run_dir / "manifest.json").read_bytes())
    scenario = manifest.get("scenario") or {}
    writer.attach(log_time=ns, create_time=ns, name="scenario.json", media_type="application/json",
                  data=json.dumps(scenario, indent=2).encode())
    source = Path(str(scenario.get("path", "")))
    if scenario.get("path") and source.is_file():
        writer.attach(log_time=ns, create_time=ns, name=source.name, media_type="application/toml",
                      data=source.read_bytes())


def export_mcap(run_dir: Path, out: Path | None = None, rate_hz: float = RATE_HZ) -> Path:
    """Write ``out`` (default ``RUN/run.mcap``, replaced if there) from the run directory; ConfigError (one
    line, naming the file) for a directory that is not a run's."""
    manifest = _manifest(run_dir)
    schema, blocks = _blocks(run_dir)
    out = out or run_dir / MCAP_NAME
    context = foxglove.Context()
    options = MCAPWriteOptions(compression=MCAPCompression.Zstd, chunk_size=1 << 20, profile="",
                               compression_threads=0)
    columns = [(f.name, proto_type(_kind(f.type))) for f in schema]
    writer = foxglove.open_mcap(out, allow_overwrite=True, context=context, writer_options=options)
    try:
        views = RunViews(context, manifest, columns, units(schema), rate_hz)
        _metadata(writer, run_dir, manifest, schema, views.base_ns)
        events = _events(run_dir)
        pending = next(events, None)
        for table in blocks:
            cols = _columns(table)
            last = float(cols["t"][-1]) if table.num_rows else float("inf")
            while pending is not None and views.event_time(pending) <= last:
                views.log_record(pending)
                pending = next(events, None)
            views.rows(cols)
        while pending is not None:
            views.log_record(pending)
            pending = next(events, None)
        views.finish()
    finally:
        writer.close()
    return out
