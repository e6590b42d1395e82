"""Strict JSON for events.jsonl and manifest.json: no NaN or Infinity, which JSON (RFC 8259) does not have.

A non-finite number is written as ``null`` and the record gets ``null_reasons``: the field's path (dots between
keys and list indices) -> what the value was (``"NaN"``, ``"Infinity"``, ``"-Infinity"``), so a reader can
tell a missing value (NaN: nothing measured, e.g. the solve time of a command that never came) from a zero.
NumPy scalars and arrays and paths are written as their plain JSON equivalents.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

REASONS = "null_reasons"


def _clean(x: Any, path: str, reasons: dict[str, str]) -> Any:
    if isinstance(x, dict):
        return {k: _clean(v, f"{path}.{k}" if path else str(k), reasons) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v, f"{path}.{i}" if path else str(i), reasons) for i, v in enumerate(x)]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist(), path, reasons)
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        reasons[path] = "NaN" if math.isnan(x) else ("Infinity" if x > 0 else "-Infinity")
        return None
    if isinstance(x, Path):
        return str(x)
    return x


def strict(record: dict[str, Any]) -> dict[str, Any]:
    """``record`` with every non-finite number replaced by null and listed under ``null_reasons``."""
    reasons: dict[str, str] = {}
    out = _clean(record, "", reasons)
    if reasons:
        out[REASONS] = {**out.get(REASONS, {}), **reasons}
    return out


def dumps(record: dict[str, Any], indent: int | None = None) -> str:
    """Strict JSON text of ``record`` (raises ValueError, never writes NaN, for anything left non-finite)."""
    return json.dumps(strict(record), indent=indent, allow_nan=False)


def _reject(constant: str) -> Any:
    raise ValueError(f"not strict JSON: {constant}")


def loads(text: str) -> Any:
    """Parse strict JSON: NaN, Infinity and -Infinity are errors (Python's json accepts them by default)."""
    return json.loads(text, parse_constant=_reject)
