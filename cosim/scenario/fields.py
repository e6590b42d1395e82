"""Field types, limits and small checks shared by the scenario models (timing, references, controllers, events).

The file format they make up is the docstring of :mod:`cosim.scenario.schema`.
"""

from __future__ import annotations

import re
from typing import Annotated, Any

from pydantic import BeforeValidator, ConfigDict, Field, Strict

from cosim.config.loading import FiniteFloat

__all__ = [
    "FORBID",
    "MAX_DURATION",
    "NAME_PATTERN",
    "Positive",
    "PositiveTime",
    "StrictBool",
    "StrictStr",
    "Time",
    "array_length",
    "check_name",
]

#: Longest scenario, s (one day).
MAX_DURATION = 86400.0
#: Scenario and controller names: one Zenoh key chunk (the same rule as ``cosim.bus.keys.NAME_PATTERN``).
NAME_PATTERN = re.compile(r"[A-Za-z0-9_.-]{1,64}")

StrictBool = Annotated[bool, Strict()]
StrictStr = Annotated[str, Strict()]
Time = Annotated[FiniteFloat, Field(ge=0.0, le=MAX_DURATION)]
PositiveTime = Annotated[FiniteFloat, Field(gt=0.0, le=MAX_DURATION)]
Positive = Annotated[FiniteFloat, Field(gt=0.0)]

#: Every scenario model: unknown keys are errors, a validated model never changes.
FORBID = ConfigDict(extra="forbid", frozen=True)


def array_length(what: str, lo: int, hi: int) -> BeforeValidator:
    """An array-length pre-check: a length error alone, not one more after every bad item ("too_short")."""

    def check(v: Any) -> Any:
        if not isinstance(v, list | tuple):
            raise ValueError(f"must be an array of {what}")
        if not lo <= len(v) <= hi:
            raise ValueError(f"needs {lo} to {hi} {what} (got {len(v)})")
        return v

    return BeforeValidator(check)


def check_name(v: str, what: str) -> str:
    """``v`` if it is a valid scenario or controller name (one Zenoh key chunk), else ValueError."""
    if NAME_PATTERN.fullmatch(v) is None:
        raise ValueError(f"{what} must be 1 to 64 characters from A-Z a-z 0-9 _ . - (got {v!r})")
    return v
