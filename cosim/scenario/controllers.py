"""The ``[[controllers]]`` tables of a scenario: which process to run (or attach to) under which name."""

from __future__ import annotations

import importlib.util
import math
import re
from datetime import date, datetime, time
from typing import Any

from pydantic import BaseModel, Field, field_validator

from cosim.config.errors import LocatedValueError
from cosim.scenario.fields import FORBID, StrictBool, StrictStr, check_name

__all__ = ["MAX_CONTROLLERS", "MODULE_PATTERN", "RESERVED_CONTROLLER_NAMES", "ControllerSpec"]

MAX_CONTROLLERS = 16
#: A dotted module path of identifiers (what ``python -m`` accepts).
MODULE_PATTERN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*")
#: The master's own liveliness name on the bus; no controller may take it.
RESERVED_CONTROLLER_NAMES = frozenset({"master"})


def _check_json(value: Any, loc: tuple[str | int, ...] = ()) -> None:
    """Raise LocatedValueError at the first value that JSON (and a controller's ``--params``) cannot carry."""
    if isinstance(value, bool | str):
        return
    if isinstance(value, int):
        if not -(2**63) <= value < 2**63:
            raise LocatedValueError(loc, f"integers must fit in 64 bits (got {value})")
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise LocatedValueError(loc, f"must be a finite number (got {value!r})")
        return
    if isinstance(value, datetime | date | time):
        raise LocatedValueError(loc, f"dates and times cannot be passed to a controller (got {value})")
    if isinstance(value, list | tuple):
        for i, item in enumerate(value):
            _check_json(item, (*loc, i))
        return
    if isinstance(value, dict):
        for key, item in value.items():
            _check_json(item, (*loc, str(key)))
        return
    raise LocatedValueError(loc, f"not a JSON value (got {type(value).__name__})")


class ControllerSpec(BaseModel):
    """One controller process; every one sees every state (shadow mode), only the active one flies."""

    model_config = FORBID

    name: StrictStr
    module: StrictStr
    active: StrictBool = False
    params: dict[str, Any] = Field(default_factory=dict)
    attach: StrictBool = False

    @field_validator("name")
    @classmethod
    def _name_ok(cls, v: str) -> str:
        check_name(v, "controller name")
        if v in RESERVED_CONTROLLER_NAMES:
            raise ValueError(f"controller name {v!r} is reserved for the master")
        return v

    @field_validator("module")
    @classmethod
    def _module_findable(cls, v: str) -> str:
        if v.endswith(".py"):  # a controller file, relative to the scenario file (checked when it is loaded)
            return v
        if MODULE_PATTERN.fullmatch(v) is None:
            raise ValueError("module must be a dotted module path such as 'controllers.geometric' or a controller "
                             f"file 'path/to/controller.py' (got {v!r})")
        try:  # find_spec imports the parent packages: any exception there means "cannot run it"
            spec = importlib.util.find_spec(v)
            package = spec is not None and spec.submodule_search_locations is not None
            main = importlib.util.find_spec(f"{v}.__main__") if package else spec
        except Exception as err:
            raise ValueError(f"module {v!r} cannot be imported ({type(err).__name__}: {err})") from None
        if spec is None:
            raise ValueError(f"module {v!r} not found (python -m {v} would fail)")
        if main is None:
            raise ValueError(f"module {v!r} is a package without __main__; name the module to run")
        return v

    @field_validator("params")
    @classmethod
    def _params_json(cls, v: dict[str, Any]) -> dict[str, Any]:
        _check_json(v)
        return v
