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

Variants are expanded in the order grid × Monte-Carlo samples × controllers × seeds, each built with
:func:`cosim.scenario.schema.scenario_from_dict` (so every scenario rule applies), and keyed by a SHA-256 of
its resolved parameters: the validated scenario (with the vehicle and environment file *contents*), and the
settling time. Two variants that resolve to the same key are one variant (the first kept).
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import re
import tomllib
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, Strict, field_validator, model_validator

from cosim.config.errors import ConfigError
from cosim.config.loading import FiniteFloat, load_toml
from cosim.scenario.schema import MAX_DURATION, Scenario, load_scenario, scenario_from_dict

__all__ = ["Distribution", "MonteCarlo", "Sweep", "SweepController", "SweepFile", "Variant", "load_sweep",
           "parse_path"]

#: Sweep names: short, so that ``<name>-<12 hex>`` stays a valid run id.
SWEEP_NAME = re.compile(r"[A-Za-z0-9_.-]{1,32}")
#: A dotted path with optional list indices: ``effects.force_offset.offsets``, ``reference.position[0]``.
_PATH = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(?:\[\d+\])*(?:\.[A-Za-z_][A-Za-z0-9_]*(?:\[\d+\])*)*")
_TOKEN = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]")
#: First path segments: the scenario's own fields, plus the alias for the active controller.
ROOTS = (*Scenario.model_fields, "controller")
MAX_VARIANTS = 100_000
#: Bump when the meaning of a key changes (what goes into the hash).
KEY_VERSION = 1
_DISTRIBUTIONS = ("uniform", "normal", "loguniform", "integers", "choice")

_FORBID = ConfigDict(extra="forbid", frozen=True)
Seed = Annotated[int, Strict(), Field(ge=0, lt=2**31)]


def parse_path(path: str) -> tuple[str | int, ...]:
    """``"a.b[2].c"`` → ``("a", "b", 2, "c")``; ValueError if it is not a path into a scenario."""
    if not isinstance(path, str) or _PATH.fullmatch(path) is None:
        raise ValueError(f"{path!r} is not a dotted path such as 'effects.force_offset.offsets' or "
                         "'reference.position[0]'")
    tokens: list[str | int] = [m[1] if m[1] else int(m[2]) for m in _TOKEN.finditer(path)]
    if tokens[0] not in ROOTS:
        raise ValueError(f"{path!r}: unknown scenario field {tokens[0]!r} (known: {', '.join(ROOTS)})")
    return tuple(tokens)


def _flatten(table: dict[str, Any], is_leaf: Any, prefix: str = "") -> dict[str, Any]:
    """Nested TOML tables (unquoted dotted keys) → dotted paths; ``is_leaf(value)`` stops the descent."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        path = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict) and not is_leaf(value):
            out.update(_flatten(value, is_leaf, path))
        else:
            out[path] = value
    return out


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
        return _flatten(v, _is_distribution) if isinstance(v, dict) else v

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
        flat = _flatten(v, lambda _value: False)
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


@dataclass(frozen=True)
class Variant:
    """One run of a sweep: the scenario document to fly and what identifies it. Picklable (plain data)."""

    index: int
    key: str  # SHA-256 (hex) of the resolved parameters
    run_id: str
    #: What was swept, ``{path: value}``, plus ``controller`` and ``seed`` (always present).
    params: dict[str, Any]
    controller: str
    module: str
    controller_params: dict[str, Any]
    seed: int
    data: dict[str, Any]  # the scenario document (vehicle/environment relative to base_dir)
    base_dir: str
    settle: float

    def label(self, width: int = 60, *, identity: bool = True) -> str:
        """``path=value …`` of what this variant sets (with ``controller`` and ``seed`` unless ``identity=False``)."""
        shown = self.params if identity else {k: v for k, v in self.params.items() if k not in ("controller", "seed")}
        text = " ".join(f"{k}={_short(v)}" for k, v in shown.items())
        return text if len(text) <= width else text[: width - 1] + "…"


def _short(value: Any, width: int = 32) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    text = json.dumps(value, separators=(",", ":")) if not isinstance(value, str) else value
    return text if len(text) <= width else text[: width - 1] + "…"


@dataclass
class Sweep:
    """A loaded sweep: its file, the base scenario, and the checked, de-duplicated variants."""

    path: Path
    spec: SweepFile
    scenario_path: Path
    variants: list[Variant]
    #: The swept paths in order (grid, then Monte-Carlo), without ``controller`` and ``seed``.
    swept: list[str]
    duplicates: int = 0

    @property
    def name(self) -> str:
        return self.spec.name


def _set(data: Any, tokens: tuple[str | int, ...], value: Any) -> None:
    """Set ``data[tokens…] = value``, creating missing tables; ValueError says where the path breaks."""
    node = data
    for depth, tok in enumerate(tokens):
        last = depth == len(tokens) - 1
        where = _format(tokens[:depth]) or "the scenario"
        if isinstance(tok, int):
            if not isinstance(node, list):
                raise ValueError(f"{where} is not an array (cannot index [{tok}])")
            if not tok < len(node):
                raise ValueError(f"{where} has {len(node)} entries (no [{tok}])")
            if last:
                node[tok] = value
            else:
                node = node[tok]
        else:
            if not isinstance(node, dict):
                raise ValueError(f"{where} is not a table (cannot set {tok!r})")
            if last:
                node[tok] = value
            else:
                if node.get(tok) is None:
                    node[tok] = {}
                node = node[tok]


def _format(tokens: tuple[str | int, ...]) -> str:
    out = ""
    for t in tokens:
        out += f"[{t}]" if isinstance(t, int) else (f".{t}" if out else t)
    return out


def _active_index(data: dict[str, Any]) -> int:
    controllers = data.get("controllers")
    if isinstance(controllers, list):
        for i, c in enumerate(controllers):
            if isinstance(c, dict) and c.get("active") is True:
                return i
    raise ValueError("the scenario has no active controller")


def variant_key(scenario: Scenario, settle: float) -> str:
    """SHA-256 of what a run's results depend on: the validated scenario, the files' contents, the settling."""
    document = scenario.model_dump(mode="json")
    payload = {"version": KEY_VERSION, "scenario": document, "settle": settle,
               "vehicle_model": scenario.vehicle_model.model_dump(mode="json"),
               "environment_model": scenario.environment_model.model_dump(mode="json")}
    if scenario.plant_vehicle is not None:  # the plant's own truth (absent: keys as before the field existed)
        payload["plant_vehicle_model"] = scenario.plant_vehicle_model.model_dump(mode="json")
    canonical = json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(canonical.encode()).hexdigest()


def load_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep file, expand and validate every variant; any problem raises ConfigError.

    The error names the sweep file and, for a variant, its index, what it sets, and the scenario field.
    """
    p = Path(path)
    spec = load_toml(p, SweepFile)
    scenario_path = (p.parent / spec.scenario) if not Path(spec.scenario).is_absolute() else Path(spec.scenario)
    load_scenario(scenario_path)  # the base alone must be valid (its own errors name its own file)
    document = tomllib.loads(scenario_path.read_text(encoding="utf-8"))
    if spec.duration is not None:
        document["duration"] = spec.duration
        document["events"] = [e for e in document.get("events", []) if not (isinstance(e, dict) and
                                                                            _number(e.get("at")) > spec.duration)]
    if spec.mode is not None:
        document.setdefault("timing", {})["mode"] = spec.mode

    grid_paths = list(spec.grid)
    grid_points = [dict(zip(grid_paths, combo)) for combo in itertools.product(*spec.grid.values())]
    samples = spec.monte_carlo.draw() if spec.monte_carlo is not None else [{}]
    controllers: list[SweepController | None] = list(spec.controllers) or [None]
    seeds: list[int | None] = list(spec.seeds) if spec.seeds is not None else [None]
    total = len(grid_points) * len(samples) * len(controllers) * len(seeds)
    if total > MAX_VARIANTS:
        raise ConfigError(f"{total} variants: at most {MAX_VARIANTS} per sweep", path=p)
    swept = grid_paths + (list(spec.monte_carlo.params) if spec.monte_carlo else [])
    base_dir = scenario_path.parent.resolve()

    variants: list[Variant] = []
    seen: dict[str, int] = {}
    duplicates = 0
    for index, (point, sample, ctrl, seed) in enumerate(itertools.product(grid_points, samples, controllers, seeds)):
        assignments = {**point, **sample}
        data = copy.deepcopy(document)
        shown = {**assignments, **({"controller": ctrl.name} if ctrl is not None else {}),
                 **({"seed": seed} if seed is not None else {})}
        try:
            active = _active_index(data)
            if ctrl is not None:
                data["controllers"][active] = {"name": ctrl.name, "module": ctrl.module, "active": True,
                                               "params": copy.deepcopy(ctrl.params)}
            if seed is not None:
                data["seed"] = seed
            for swept_path, value in assignments.items():
                tokens = parse_path(swept_path)
                if tokens[0] == "controller":
                    tokens = ("controllers", active, *tokens[1:])
                _set(data, tokens, copy.deepcopy(value))
        except ValueError as err:
            raise ConfigError(f"{_describe(shown)}: {err}", path=p, field=f"variants[{index}]") from None
        try:
            scenario = scenario_from_dict(data, base_dir=base_dir)
        except ConfigError as err:
            where = f"{err.field}: " if err.field else ""
            raise ConfigError(f"{_describe(shown)}: {where}{err.message}", path=p,
                              field=f"variants[{index}]") from None
        attached = [i for i, c in enumerate(scenario.controllers) if c.attach]
        if attached:
            raise ConfigError(f"{_describe(shown)}: controllers[{attached[0]}].attach: a sweep starts every "
                              "controller itself (each run has its own port); attach = true is for cosim run",
                              path=p, field=f"variants[{index}]")
        key = variant_key(scenario, spec.settle)
        if key in seen:
            duplicates += 1
            continue
        seen[key] = index
        active_spec = scenario.controller(scenario.active_controller)
        params = {**assignments, "controller": active_spec.name, "seed": scenario.seed}
        variants.append(Variant(index=len(variants), key=key, run_id=f"{spec.name}-{key[:12]}", params=params,
                                controller=active_spec.name, module=active_spec.module,
                                controller_params=dict(active_spec.params), seed=scenario.seed, data=data,
                                base_dir=str(base_dir), settle=spec.settle))
    return Sweep(path=p, spec=spec, scenario_path=scenario_path, variants=variants, swept=swept,
                 duplicates=duplicates)


def _number(value: Any) -> float:
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else -math.inf


def _describe(assignments: dict[str, Any]) -> str:
    if not assignments:
        return "(base scenario)"
    return "(" + ", ".join(f"{k}={_short(v)}" for k, v in assignments.items()) + ")"
