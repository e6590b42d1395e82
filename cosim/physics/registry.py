"""The effect registry: every effect declared once, every list of effects derived from here.

An effect is an :class:`~cosim.physics.effects.Effect` in its own module under ``cosim/physics/effects/``
(``EFFECT = Effect(...)``, or ``EFFECTS = (...)`` for several): name, parameters with units, defaults and
physical ranges, its CasADi term, the stage at which the plant evaluates it, its scenario section and its
identification candidates. From the declarations derive:

- the plant's parameter table and so the FMU's variables (:mod:`cosim.physics.params`, ``cosim.fmu.variables``)
  and its wrench outputs ``<effect>.fx`` … (:data:`cosim.physics.plant.EFFECTS`);
- the plant's dynamics (:mod:`cosim.physics.plant` sums the terms stage by stage) and the NMPC family's
  prediction model with identified effects (:meth:`cosim.physics.prediction.PredictionModel.with_effects`);
- the scenario's ``[effects]`` sections (:mod:`cosim.config.effects`) and their FMU values
  (:func:`fmu_values`), ``cosim hover --effect``;
- identification's vocabulary (:func:`candidates`, ``cosim.config.environment.EffectName``), each candidate's
  bounds (:func:`candidate_bounds`) and its term with free parameters (:func:`candidate_values`);
- the table in ``docs/effects.md`` (:func:`markdown_table`; a test checks it is up to date).

Adding an effect
----------------
1. Write ``cosim/physics/effects/<name>.py``: the physics as plain CasADi functions of explicit parameters, a
   ``_term(ctx, values)`` returning the body wrench from an :class:`~cosim.physics.effects.EffectContext`, and
   ``EFFECT = Effect(name, order, stage, summary, params=(Param(...), ...), term=_term, config="ClassName",
   candidates=(...))``. ``order`` places it in the FMU's outputs and the logs' columns.
2. Regenerate the docs table: ``python -m cosim.physics.registry > docs/effects.md``.
3. Add its tests (the registry's parametrised tests cover config, FMU variables and the wrench output; test the
   physics law itself against its reference).
The FMU is rebuilt (its inputs changed), scenarios get a section ``[effects.<name>]``, logs a column group.
"""

from __future__ import annotations

import functools
import importlib
import math
import pkgutil
from collections.abc import Mapping, Sequence
from typing import Any

from cosim.physics import effects as _package
from cosim.physics.effects import AXES, Candidate, Effect, Param


@functools.cache
def all_effects() -> tuple[Effect, ...]:
    """Every declared effect, in ``order``."""
    found: list[Effect] = []
    for info in pkgutil.iter_modules(_package.__path__):
        module = importlib.import_module(f"{_package.__name__}.{info.name}")
        found += [module.EFFECT] if hasattr(module, "EFFECT") else list(getattr(module, "EFFECTS", ()))
    names = [e.name for e in found]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise RuntimeError(f"effects declared twice: {dupes}")
    return tuple(sorted(found, key=lambda e: e.order))


def effect(name: str) -> Effect:
    for e in all_effects():
        if e.name == name:
            return e
    raise KeyError(f"unknown effect {name!r}; known: {', '.join(e.name for e in all_effects())}")


def plant_effects() -> tuple[Effect, ...]:
    """Effects the plant models (not identification-only vehicle corrections)."""
    return tuple(e for e in all_effects() if e.stage != "vehicle")


def wrench_effects() -> tuple[Effect, ...]:
    """Effects whose wrench the plant reports (FMU outputs ``<name>.fx`` …, log columns ``<name>_fx`` …)."""
    return tuple(e for e in all_effects() if e.wrench)


def stage(name: str) -> tuple[Effect, ...]:
    return tuple(e for e in all_effects() if e.stage == name)


def configurable() -> tuple[Effect, ...]:
    """Effects with a scenario section ``[effects.<name>]``."""
    return tuple(e for e in all_effects() if e.config)


def deterministic() -> tuple[Effect, ...]:
    """Effects a prediction model may include (and identification's closed loop takes from its model)."""
    return tuple(e for e in configurable() if e.deterministic and e.term is not None)


def candidates() -> tuple[tuple[Effect, Candidate], ...]:
    """Every identification candidate with the effect declaring it."""
    return tuple((e, c) for e in all_effects() for c in e.candidates)


def vocabulary() -> tuple[str, ...]:
    """The names an environment file may declare and identification may find (DESIGN.md §3)."""
    return tuple(c.name for _, c in candidates())


def source_param(e: Effect, source: str) -> tuple[Param, int]:
    """The Param (and vec3 component, else 0) a candidate's ``sources`` entry ``key`` or ``key.c`` refers to."""
    key, _, c = source.partition(".")
    return e.param(key), AXES.index(c) if c else 0


def candidate_bounds(e: Effect, c: Candidate) -> list[tuple[float, float, float]]:
    """(default, lower, upper) of each of the candidate's fitted parameters, from its source Param (±inf where
    the Param is unbounded); empty for a vehicle correction (no sources: bounds from the vehicle)."""
    out = []
    for source in c.sources:
        p, k = source_param(e, source)
        lower, upper = -math.inf if p.min is None else p.min, math.inf if p.max is None else p.max
        out.append((p.component_default(k), lower, upper))
    return out


def candidate_values(e: Effect, c: Candidate, theta: Sequence[Any], n_rotors: int, rotor: int | None = None,
                     given: Mapping[str, Any] | None = None, vec3: Any = None) -> dict[str, Any]:
    """The term's ``values`` with the candidate's fitted parameters at ``theta`` (``c.params`` order, e.g. free
    symbols), the others at ``given`` (by ``Param.key``) or their defaults. ``rotor`` (0-based): which rotor a
    per-rotor candidate is about (the other rotors keep the default); ``vec3`` builds a 3-vector (default: a
    tuple, for CasADi pass ``lambda v: ca.vertcat(*v)``)."""
    given = dict(given or {})
    comps: dict[str, list[Any]] = {}
    out: dict[str, Any] = {}
    for p in e.params:
        value = given.get(p.key, p.default)
        if p.shape == "vec3":
            comps[p.key] = list(value)
        elif p.shape == "rotor":
            seq = list(value) if isinstance(value, (list, tuple)) else [value] * n_rotors
            out[p.key] = [seq[i] if i < len(seq) else p.component_default() for i in range(n_rotors)]
        else:
            out[p.key] = value
    for source, th in zip(c.sources, theta):
        p, k = source_param(e, source)
        if p.shape == "vec3":
            comps[p.key][k] = th
        elif p.shape == "rotor":
            if rotor is None:
                raise ValueError(f"candidate {c.name!r} is per rotor: say which rotor")
            out[p.key][rotor] = th
        else:
            out[p.key] = th
    make = vec3 or tuple
    return out | {key: make(v) for key, v in comps.items()}


# --- FMU values of a scenario section -----------------------------------------------------------------------
def fmu_values(e: Effect, section: Mapping[str, Any], n_rotors: int, max_rotors: int) -> dict[str, float | bool]:
    """The FMU variables of one effect from its scenario section (``model_dump()``): switch and parameters.

    Per-rotor lists fill the vehicle's rotors from rotor 1; the rest keep the parameter's default.
    """
    out: dict[str, float | bool] = {}
    if e.fmu_enabled is not None:
        out[e.enabled_name] = bool(section.get("enabled", False))
    for p in e.params:
        value = section.get(p.key, p.default)
        if p.shape == "scalar":
            out[p.fmu_name(e.name)] = float(value)
        elif p.shape == "vec3":
            out |= {p.fmu_name(e.name, c=c): float(v) for c, v in zip(AXES, value)}
        else:
            if len(value) > n_rotors:
                raise ValueError(f"{len(value)} per-rotor {p.key} values for a vehicle with {n_rotors} rotors")
            for i in range(1, max_rotors + 1):
                out[p.fmu_name(e.name, i=i)] = float(value[i - 1]) if i <= len(value) else p.component_default()
    return out


# --- documentation ------------------------------------------------------------------------------------------
def _range(p: Param) -> str:
    lo = "−∞" if p.min is None else f"{p.min:g}"
    hi = "∞" if p.max is None else f"{p.max:g}"
    return f"[{lo}, {hi}]"


def _default(p: Param) -> str:
    if isinstance(p.default, tuple):
        return "(" + ", ".join(f"{v:g}" for v in p.default) + ")"
    return f"{p.default:g}" + (" per rotor" if p.shape == "rotor" else "")


def _rows(effects: Sequence[Effect]) -> list[str]:
    rows = ["| effect | stage | parameter | default | unit | range | FMU variable | identified as |",
            "|---|---|---|---|---|---|---|---|"]
    for e in effects:
        found = ", ".join(f"{c.name} ({', '.join(c.params)})" for c in e.candidates) or "—"
        if not e.params:
            rows.append(f"| `{e.name}` | {e.stage} | — | | | | | {found} |")
        for k, p in enumerate(e.params):
            c = "{c}" if p.shape == "vec3" else ""
            fmu = p.fmu_name(e.name, c=c or "", i=0).replace("rotor[0]", "rotor[i]")
            if p.shape == "vec3":
                fmu = p.fmu.format(c="x|y|z") if p.fmu else f"{e.name}.{p.key}.x|y|z"
            head = f"`{e.name}` | {e.stage}" if k == 0 else " | "
            rows.append(f"| {head} | `{p.key}` | {_default(p)} | {p.unit} | {_range(p)} | `{fmu}` | "
                        f"{found if k == 0 else ''} |")
    return rows


def markdown_table() -> str:
    """``docs/effects.md``: every effect, its parameters and where they appear."""
    lines = [
        "# Effects",
        "",
        "<!-- Generated by `python -m cosim.physics.registry > docs/effects.md` from cosim/physics/effects/;"
        " do not edit. tests/test_effect_registry.py checks it is current. -->",
        "",
        "Each effect is declared once in its module under `cosim/physics/effects/` (see `cosim/physics/registry.py`"
        " for how to add one). A scenario switches it in `[effects.<name>]` with the parameters below; the FMU has"
        " `<name>.enabled` and the variables listed, and reports the effect's wrench as `<name>.fx` … `<name>.tz`.",
        "",
        *(f"- `{e.name}` ({e.stage}): {e.summary}" + (f" — {e.reference}" if e.reference else "")
          for e in all_effects()),
        "",
        *_rows(all_effects()),
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown_table(), end="")
