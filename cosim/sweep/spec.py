"""Sweep files: one base scenario, the parameters to vary, and the expansion into checked variants.

Format (TOML; paths relative to the sweep file)::

    name = "offset_sweep"              # [A-Za-z0-9_.-]{1,32}; run ids are <name>-<12 hex of the variant key>
    description = "..."                # optional
    scenario = "../thesis_offset.toml" # the base scenario
    duration = 4.0                     # optional: every run's duration, s (later events are dropped)
    mode = "lockstep"                  # optional: every run's timing.mode ("lockstep" | "realtime")
    settle = 1.0                       # s: tracking-error statistics over t >= settle (default 1.0)
    seeds = [1, 2, 3]                  # optional: × these values of the scenario's `seed`

    [grid]                             # full factorial: every combination of these values
    "effects.force_offset.offsets" = [[0.0, 0.0, 1.3, 0.0, 0.0, 1.3], [0.0, 0.0, 2.6, 0.0, 0.0, 2.6]]
    "reference.position" = [[1.0, 0.0, 0.6], [0.9, 0.0, 0.6]]
    "timing.mode" = ["lockstep"]

    [monte_carlo]                      # `samples` random draws, each crossed with every grid point
    samples = 8
    seed = 0                           # the sampler's seed (each parameter draws from its own stream)
    [monte_carlo.params]
    "effects.wall.attraction" = { uniform = [0.05, 0.2] }
    "reference.position[0]" = { normal = [0.9, 0.02] }   # [mean, std]
    # also: loguniform = [lo, hi] (lo > 0), integers = [lo, hi] (inclusive), choice = [v1, v2, ...]

    [[controllers]]                    # optional: × these, each replacing the scenario's active controller
    name = "pid"
    module = "controllers.geometric"
    params = { position_frequency = 3.0 }

Parameters are addressed by dotted paths into the scenario document, ``a.b[2].c``: ``effects.force_offset.offsets``,
``reference.position``, ``seed``, ``timing.mode``, ``controllers[1].params.position_frequency``; the alias
``controller.…`` means the active controller's table (after the ``[[controllers]]`` replacement), e.g.
``controller.params.position_frequency``. Missing tables on the way are created; list indices must exist. In
``[grid]`` an unquoted dotted key (a TOML sub-table) is the same as the quoted path.

Variants are expanded (:func:`cosim.sweep.variants.load_sweep`) in the order grid × Monte-Carlo samples ×
controllers × seeds, each built with :func:`cosim.scenario.loading.scenario_from_dict` (so every scenario rule
applies), and keyed by a SHA-256 of its resolved parameters: the validated scenario (with the vehicle and
environment file *contents*), and the settling time. Two variants that resolve to the same key are one variant
(the first kept). This module is the file as written; paths into the scenario are :mod:`cosim.sweep.paths`.
"""

from __future__ import annotations

import copy
import math
import re
import zlib
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, Strict, field_validator, model_validator

from cosim.config.loading import FiniteFloat
from cosim.scenario.fields import MAX_DURATION
from cosim.sweep.paths import flatten, parse_path

__all__ = ["MAX_VARIANTS", "Distribution", "MonteCarlo", "SweepController", "SweepFile"]

#: Sweep names: short, so that ``<name>-<12 hex>`` stays a valid run id.
SWEEP_NAME = re.compile(r"[A-Za-z0-9_.-]{1,32}")
MAX_VARIANTS = 100_000
_DISTRIBUTIONS = ("uniform", "normal", "loguniform", "integers", "choice")

_FORBID = ConfigDict(extra="forbid", frozen=True)
Seed = Annotated[int, Strict(), Field(ge=0, lt=2**31)]


class Distribution(BaseModel):
    """One Monte-Carlo parameter: exactly one of the keys below."""

    model_config = _FORBID

    uniform: tuple[FiniteFloat, FiniteFloat] | None = None  # [lo, hi]
    normal: tuple[FiniteFloat, FiniteFloat] | None = None  # [mean, std]
    loguniform: tuple[FiniteFloat, FiniteFloat] | None = None  # [lo, hi], 0 < lo
    integers: tuple[Annotated[int, Strict()], Annotated[int, Strict()]] | None = None  # [lo, hi], inclusive
    choice: Annotated[list[Any], Field(min_length=1)] | None = None

    @model_validator(mode="after")
    def _one(self) -> Distribution:
        given = [k for k in _DISTRIBUTIONS if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of {', '.join(_DISTRIBUTIONS)} (got {', '.join(given) or 'none'})")
        kind = given[0]
        if kind in ("uniform", "loguniform", "integers"):
            lo, hi = getattr(self, kind)
            if not lo <= hi:
                raise ValueError(f"{kind}: expected [lo, hi] with lo <= hi (got [{lo}, {hi}])")
            if kind == "loguniform" and not lo > 0:
                raise ValueError(f"loguniform: lo must be > 0 (got {lo})")
        if kind == "normal" and not self.normal[1] >= 0:  # type: ignore[index]
            raise ValueError(f"normal: the standard deviation must be >= 0 (got {self.normal[1]})")  # type: ignore[index]
        return self

    @property
    def kind(self) -> str:
        return next(k for k in _DISTRIBUTIONS if getattr(self, k) is not None)

    def sample(self, rng: np.random.Generator, n: int) -> list[Any]:
        """``n`` draws as plain Python values (floats, ints, or the choices themselves)."""
        kind = self.kind
        if kind == "uniform":
            assert self.uniform is not None
            return [float(x) for x in rng.uniform(*self.uniform, size=n)]
        if kind == "normal":
            assert self.normal is not None
            return [float(x) for x in rng.normal(*self.normal, size=n)]
        if kind == "loguniform":
            assert self.loguniform is not None
            lo, hi = self.loguniform
            return [float(x) for x in np.exp(rng.uniform(math.log(lo), math.log(hi), size=n))]
        if kind == "integers":
            assert self.integers is not None
            return [int(x) for x in rng.integers(self.integers[0], self.integers[1] + 1, size=n)]
        assert self.choice is not None
        return [copy.deepcopy(self.choice[int(i)]) for i in rng.integers(0, len(self.choice), size=n)]


def _is_distribution(value: dict[str, Any]) -> bool:
    return any(k in value for k in _DISTRIBUTIONS)


class MonteCarlo(BaseModel):
    model_config = _FORBID

    samples: Annotated[int, Strict(), Field(ge=1, le=MAX_VARIANTS)]
    seed: Seed = 0
    params: Annotated[dict[str, Distribution], Field(min_length=1)]

    @field_validator("params", mode="before")
    @classmethod
    def _flat(cls, v: Any) -> Any:
        return flatten(v, _is_distribution) if isinstance(v, dict) else v

    @field_validator("params")
    @classmethod
    def _paths(cls, v: dict[str, Distribution]) -> dict[str, Distribution]:
        for path in v:
            parse_path(path)
        return v

    def draw(self) -> list[dict[str, Any]]:
        """The samples, each ``{path: value}``; a parameter's stream depends only on ``seed`` and its path."""
        columns = {path: d.sample(np.random.default_rng([self.seed, zlib.crc32(path.encode())]), self.samples)
                   for path, d in self.params.items()}
        return [{path: values[i] for path, values in columns.items()} for i in range(self.samples)]


class SweepController(BaseModel):
    """A controller that replaces the scenario's active one (it becomes ``active = true``)."""

    model_config = _FORBID

    name: Annotated[str, Strict()]
    module: Annotated[str, Strict()]
    params: dict[str, Any] = Field(default_factory=dict)


class SweepFile(BaseModel):
    """The sweep file as written (see the module doc)."""

    model_config = _FORBID

    name: Annotated[str, Strict()]
    description: Annotated[str, Strict()] = ""
    scenario: Annotated[str, Strict()]
    duration: Annotated[FiniteFloat, Field(gt=0.0, le=MAX_DURATION)] | None = None
    mode: Literal["lockstep", "realtime"] | None = None
    settle: Annotated[FiniteFloat, Field(ge=0.0, le=MAX_DURATION)] = 1.0
    seeds: Annotated[list[Seed], Field(min_length=1)] | None = None
    grid: dict[str, Annotated[list[Any], Field(min_length=1)]] = Field(default_factory=dict)
    monte_carlo: MonteCarlo | None = None
    controllers: list[SweepController] = Field(default_factory=list)

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        if SWEEP_NAME.fullmatch(v) is None:
            raise ValueError(f"name must be 1 to 32 characters from A-Z a-z 0-9 _ . - (got {v!r})")
        return v

    @field_validator("grid", mode="before")
    @classmethod
    def _flat(cls, v: Any) -> Any:
        if not isinstance(v, dict):
            return v
        flat = flatten(v, lambda _value: False)
        for path, values in flat.items():
            if not isinstance(values, list):
                raise ValueError(f"{path}: expected an array of values (got {type(values).__name__})")
        return flat

    @field_validator("grid")
    @classmethod
    def _paths(cls, v: dict[str, list[Any]]) -> dict[str, list[Any]]:
        for path in v:
            parse_path(path)
        return v

    @model_validator(mode="after")
    def _consistent(self) -> SweepFile:
        mc = set(self.monte_carlo.params) if self.monte_carlo else set()
        both = sorted(set(self.grid) & mc)
        if both:
            raise ValueError(f"{both[0]} is in both [grid] and [monte_carlo.params]")
        if self.seeds is not None and "seed" in set(self.grid) | mc:
            raise ValueError("seeds = [...] and a swept 'seed' parameter: give one of them")
        names = [c.name for c in self.controllers]
        dup = next((n for i, n in enumerate(names) if n in names[:i]), None)
        if dup is not None:
            raise ValueError(f"controllers: duplicate name {dup!r}")
        return self
