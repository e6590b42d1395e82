"""Scenario sweeps (grid and Monte-Carlo over any scenario parameter × controllers × seeds) on a local process
pool or on Ray, resumable, aggregated into one parquet table with summary plots; and the helpers for
controllers on other hosts (explicit Zenoh endpoints, optional TLS / mutual TLS) in :mod:`cosim.bus.remote`.

    from cosim.sweep import load_sweep, run_sweep
    result = run_sweep(load_sweep("scenarios/sweeps/wall_offset.toml"), out=Path("sweeps/wall_offset"))
    result.table            # one row per variant (pandas), also at result.table_path

The file format is the docstring of :mod:`cosim.sweep.spec`; the command line is ``cosim sweep`` (docs/sweep.md).
Names are imported lazily, so ``import cosim.sweep.commands`` (the CLI) stays cheap.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cosim.sweep.driver import SweepResult, default_out, run_sweep
    from cosim.sweep.engines import ENGINES, default_workers, ray_available
    from cosim.sweep.paths import parse_path
    from cosim.sweep.results import DETERMINISTIC, build_table, deterministic_columns
    from cosim.sweep.runner import COMPLETED, run_variant
    from cosim.sweep.spec import SweepFile
    from cosim.sweep.variants import Sweep, Variant, load_sweep

_WHERE = {
    "SweepResult": "driver", "default_out": "driver", "run_sweep": "driver",
    "ENGINES": "engines", "default_workers": "engines", "ray_available": "engines",
    "DETERMINISTIC": "results", "build_table": "results", "deterministic_columns": "results",
    "COMPLETED": "runner", "run_variant": "runner",
    "Sweep": "variants", "SweepFile": "spec", "Variant": "variants", "load_sweep": "variants", "parse_path": "paths",
}

__all__ = [
    "COMPLETED",
    "DETERMINISTIC",
    "ENGINES",
    "Sweep",
    "SweepFile",
    "SweepResult",
    "Variant",
    "build_table",
    "default_out",
    "default_workers",
    "deterministic_columns",
    "load_sweep",
    "parse_path",
    "ray_available",
    "run_sweep",
    "run_variant",
]
assert sorted(__all__) == sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f"cosim.sweep.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'cosim.sweep' has no attribute {name!r}")
