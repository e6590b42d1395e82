"""Expanding a sweep file into its variants: each one a scenario document, validated as a whole scenario,
keyed by what its results depend on, and de-duplicated. The file format is the docstring of
:mod:`cosim.sweep.spec`."""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cosim.config.errors import ConfigError
from cosim.config.loading import load_toml
from cosim.scenario.loading import load_scenario, scenario_from_dict
from cosim.scenario.schema import Scenario
from cosim.sweep.paths import parse_path, set_path
from cosim.sweep.spec import MAX_VARIANTS, SweepController, SweepFile

__all__ = ["KEY_VERSION", "Sweep", "Variant", "load_sweep", "variant_key"]

#: Bump when the meaning of a key changes (what goes into the hash).
KEY_VERSION = 1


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


def _base_document(spec: SweepFile, scenario_path: Path) -> dict[str, Any]:
    """The base scenario's TOML document with the sweep's ``duration`` and ``mode`` applied to every run."""
    document = tomllib.loads(scenario_path.read_text(encoding="utf-8"))
    if spec.duration is not None:
        document["duration"] = spec.duration
        document["events"] = [e for e in document.get("events", []) if not (isinstance(e, dict) and
                                                                            _number(e.get("at")) > spec.duration)]
    if spec.mode is not None:
        document.setdefault("timing", {})["mode"] = spec.mode
    return document


def _variant_document(document: dict[str, Any], assignments: dict[str, Any], ctrl: SweepController | None,
                      seed: int | None) -> dict[str, Any]:
    """A copy of ``document`` with one variant's controller, seed and swept values; ValueError names the path."""
    data = copy.deepcopy(document)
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
        set_path(data, tokens, copy.deepcopy(value))
    return data


def _variant_scenario(data: dict[str, Any], base_dir: Path, p: Path, index: int, shown: str) -> Scenario:
    """The variant's document validated as a scenario; a ConfigError names the variant and the field."""
    try:
        scenario = scenario_from_dict(data, base_dir=base_dir)
    except ConfigError as err:
        where = f"{err.field}: " if err.field else ""
        raise ConfigError(f"{shown}: {where}{err.message}", path=p, field=f"variants[{index}]") from None
    attached = [i for i, c in enumerate(scenario.controllers) if c.attach]
    if attached:
        raise ConfigError(f"{shown}: controllers[{attached[0]}].attach: a sweep starts every "
                          "controller itself (each run has its own port); attach = true is for cosim run",
                          path=p, field=f"variants[{index}]")
    return scenario


def load_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep file, expand and validate every variant; any problem raises ConfigError.

    The error names the sweep file and, for a variant, its index, what it sets, and the scenario field.
    """
    p = Path(path)
    spec = load_toml(p, SweepFile)
    scenario_path = (p.parent / spec.scenario) if not Path(spec.scenario).is_absolute() else Path(spec.scenario)
    load_scenario(scenario_path)  # the base alone must be valid (its own errors name its own file)
    document = _base_document(spec, scenario_path)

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
    seen: set[str] = set()
    duplicates = 0
    for index, (point, sample, ctrl, seed) in enumerate(itertools.product(grid_points, samples, controllers, seeds)):
        assignments = {**point, **sample}
        shown = _describe({**assignments, **({"controller": ctrl.name} if ctrl is not None else {}),
                           **({"seed": seed} if seed is not None else {})})
        try:
            data = _variant_document(document, assignments, ctrl, seed)
        except ValueError as err:
            raise ConfigError(f"{shown}: {err}", path=p, field=f"variants[{index}]") from None
        scenario = _variant_scenario(data, base_dir, p, index, shown)
        key = variant_key(scenario, spec.settle)
        if key in seen:
            duplicates += 1
            continue
        seen.add(key)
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
