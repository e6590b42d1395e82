"""Model closure from measured flight logs (``cosim identify``): residual → trace → add → report → what is left.

:mod:`~cosim.identify.logs` reads and validates a log (native formats in :mod:`~cosim.identify.formats`);
:mod:`~cosim.identify.samples` differentiates it; :mod:`~cosim.identify.residual` forms the declared model's
body-frame wrench residual; :mod:`~cosim.identify.library` holds the candidate effects and
:mod:`~cosim.identify.select` picks the significant ones (:mod:`~cosim.identify.search`,
:mod:`~cosim.identify.heldout`); :mod:`~cosim.identify.augment` builds the augmented model file
(:mod:`cosim.config.model_file`); :mod:`~cosim.identify.predict` compares the models open-loop;
:mod:`~cosim.identify.report` writes the report; :mod:`~cosim.identify.gp` fits a GP to what is left.
:func:`~cosim.identify.commands.run_identification` runs it all. The command and its closed-loop stage (which
fly the master) are :mod:`cosim.closure`, a layer above, calling ``identify_log`` then ``write_outcome`` once.
Method and measured figures: docs/identify.md.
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
