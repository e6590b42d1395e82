"""Model closure from measured flight logs (``cosim identify``): residual → trace → add → report → what is left.

1. :mod:`~cosim.identify.logs` reads a DESIGN.md §3 flight log (CSV, Parquet, a run directory; foreign logs
   through a mapping file) and validates it; :mod:`~cosim.identify.samples` differentiates it (Savitzky–Golay)
   and lags the commanded rotor forces; :mod:`~cosim.identify.residual` forms the body-frame force and torque
   residual of the declared vehicle + environment, excludes ground contact and splits fit / held-out in time.
2. :mod:`~cosim.identify.library` holds the candidate effects (the plant's own CasADi effect terms with free
   parameters, plus vehicle faults); :mod:`~cosim.identify.select` fits them and picks the significant ones by
   greedy forward selection on the held-out part.
3. :mod:`~cosim.identify.augment` builds the augmented model (declared environment + identified ``[[effects]]``
   + vehicle corrections) in the format :mod:`cosim.config.model_file` writes, loads and maps onto the FMU.
4. :mod:`~cosim.identify.predict` compares declared and augmented models in open-loop prediction;
   :mod:`~cosim.identify.report` writes the markdown report and figures.
5. :mod:`~cosim.identify.gp` fits a sparse GP to what no effect explains and saves it for the GP-NMPC.

:func:`~cosim.identify.commands.run_identification` runs it all; the ``cosim identify`` command and its
closed-loop stage (which fly the master) are :mod:`cosim.closure`, a layer above the master, which calls
:func:`~cosim.identify.commands.identify_log` and then :func:`~cosim.identify.commands.write_outcome` once.
"""

from __future__ import annotations

import importlib
from typing import Any

# Public API, imported lazily: ``import cosim.identify`` (and the CLI) must not pay for torch and matplotlib.
_EXPORTS = {
    "commands": ["Outcome", "identify_log", "print_summary", "run_identification", "write_outcome",
                 "write_outcome_report"],
    "gp": ["fit_residual_gp", "residual_dataset"],
    "logs": ["FlightLog", "LogMap", "load_log_map", "read_log"],
    "augment": ["model_from_identification"],
    "residual": ["Residual", "ResidualOptions", "compute_residual"],
    "select": ["FittedEffect", "Identification", "SelectOptions", "identify"],
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}
__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'cosim.identify' has no attribute {name!r}")
    return getattr(importlib.import_module(f"cosim.identify.{_WHERE[name]}"), name)
