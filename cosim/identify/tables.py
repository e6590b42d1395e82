"""``DIR/residual.parquet``: the residual and what the identified model explains, per sample, with units.

One row per free-flight sample: ``t``; the measured body-frame residual ``fx fy fz tx ty tz`` (declared model);
``model_fx … model_tz`` the identified effects' sum; ``<effect>_<axis>`` each chosen effect's own part
(``<effect>`` its key with ``[]@~`` replaced by ``_``) and ``<effect>_trace`` the variable it is traced against
(its label in the field's ``description``, its dominant axis in ``axis``: what the evidence plots show). Every
column carries its unit in the Arrow field metadata (``unit``), and the table a ``cosim.identify`` schema tag.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from cosim.identify.residual import AXES
from cosim.identify.select import Identification

UNITS = {"fx": "N", "fy": "N", "fz": "N", "tx": "N.m", "ty": "N.m", "tz": "N.m"}


def column_name(key: str) -> str:
    return re.sub(r"[\[\]@~]+", "_", key).strip("_")


def _unit(label: str) -> str:
    """The unit of a traced variable from its label, ``"height above the floor [m]"`` → ``"m"``."""
    found = re.search(r"\[([^\]]*)\]\s*$", label)
    return found.group(1) if found else ""


def write_residual_table(ident: Identification, path: Path) -> Path:
    r = ident.residual
    idx = np.flatnonzero(r.valid)
    columns: dict[str, tuple[np.ndarray, dict[str, str]]] = {"t": (r.samples.t[idx], {"unit": "s",
                                                                                        "description": "time"})}
    for j, a in enumerate(AXES):
        columns[a] = (r.residual[idx, j], {"unit": UNITS[a],
                                           "description": "measured residual of the declared model, body frame"})
    parts = {e.candidate.key: e.candidate.evaluate(r.samples, idx, e.theta)[0] for e in ident.effects}
    total = sum(parts.values()) if parts else np.zeros((len(idx), 6))
    for j, a in enumerate(AXES):
        columns[f"model_{a}"] = (np.asarray(total)[:, j], {"unit": UNITS[a],
                                                           "description": "identified effects, sum, body frame"})
    for e in ident.effects:
        key, part = e.candidate.key, parts[e.candidate.key]
        for j, a in enumerate(AXES):
            columns[f"{column_name(key)}_{a}"] = (part[:, j], {"unit": UNITS[a],
                                                               "description": f"effect {key}, body frame"})
        label, trace = e.candidate.traced
        axis = AXES[int(np.argmax(np.sqrt(np.mean((part * r.weights) ** 2, axis=0))))]  # torques / arm length
        columns[f"{column_name(key)}_trace"] = (np.asarray(trace(r.samples), dtype=float)[idx],
                                                {"unit": _unit(label), "description": label, "axis": axis})
    fields = [pa.field(name, pa.float64(), metadata=meta) for name, (_, meta) in columns.items()]
    table = pa.table([_floats(v) for v, _ in columns.values()],
                     schema=pa.schema(fields, metadata={"schema": "cosim.identify.residual/1"}))
    pq.write_table(table, path)
    return path


def _floats(values: Any) -> pa.Array:
    """A float64 Arrow array over the values' buffer (NaN stays NaN): ``pa.array`` imports pandas (0.3 s)."""
    data = np.ascontiguousarray(values, dtype=float)
    return pa.Array.from_buffers(pa.float64(), len(data), [None, pa.py_buffer(data)])
