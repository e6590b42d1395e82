"""The effect registry: every effect declared once, every list of effects derived from here.

An effect is an :class:`~cosim.physics.effects.Effect` in its own module under ``cosim/physics/effects/``
(``EFFECT = Effect(...)``, or ``EFFECTS = (...)`` for several): name, parameters with units, defaults and
physical ranges, its CasADi term, the stage at which the plant evaluates it, its scenario section and its
identification candidates. From the declarations derive the plant's parameter table, FMU variables and wrench
outputs (:mod:`cosim.physics.params`, :data:`cosim.physics.plant.EFFECTS`); the plant's dynamics and the NMPC
family's prediction model with identified effects; the scenario's ``[effects]`` sections and their FMU values
(:func:`fmu_values`); identification's vocabulary (:func:`candidates`), bounds (:func:`candidate_bounds`) and
terms (:func:`candidate_values`); and the table in ``docs/effects.md`` (:func:`markdown_table`, checked by a
test). Adding an effect, step by step: docs/architecture.md ("Where to add").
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


@functools.cache
def _by_name() -> dict[str, tuple[Effect, Candidate]]:
    return {c.name: (e, c) for e, c in candidates()}


def candidate(name: str) -> tuple[Effect, Candidate]:
    """The candidate called ``name`` with the effect declaring it."""
    try:
        return _by_name()[name]
    except KeyError:
        raise KeyError(f"unknown candidate {name!r}; known: {', '.join(vocabulary())}") from None


def search_order() -> tuple[tuple[Effect, Candidate], ...]:
    """The candidates in the order identification lists them (``Candidate.order``, else the effect's)."""
    return tuple(sorted(candidates(), key=lambda ec: ec[0].order if ec[1].order is None else ec[1].order))


def corrections() -> tuple[Candidate, ...]:
    """The candidates that correct a vehicle field (mass, inertia, rotor lag) instead of adding a wrench."""
    return tuple(c for _, c in candidates() if c.vehicle_field)


def correcting(vehicle_field: str) -> Candidate:
    """The candidate correcting ``vehicle_field``."""
    for c in corrections():
        if c.vehicle_field == vehicle_field:
            return c
    raise KeyError(f"no candidate corrects the vehicle's {vehicle_field!r}")


def bias_carrier() -> Effect:
    """The plant effect that carries the constant biases in a model file (``Candidate.via``)."""
    (name,) = {c.via for _, c in candidates() if c.bias is not None}
    return effect(name)


def hint(a: str, b: str) -> str:
    """Which excitation separates candidates ``a`` and ``b`` (declared on either of the two)."""
    for x, y in ((a, b), (b, a)):
        found = dict(candidate(x)[1].hints).get(y)
        if found:
            return found
    return "fly a manoeuvre that excites them differently"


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
                     given: Mapping[str, Any] | None = None, vec3: Any = None,
                     fixed: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The term's ``values`` with the candidate's fitted parameters at ``theta`` (``c.params`` order, e.g. free
    symbols), its ``fixed`` ones at ``fixed`` (by their names in the result), the others at ``given`` (by
    ``Param.key``) or their defaults. ``rotor`` (0-based): which rotor a per-rotor candidate is about (the other
    rotors keep the default); ``vec3`` builds a 3-vector (default: a tuple, for CasADi pass
    ``lambda v: ca.vertcat(*v)``)."""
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
    fixed = fixed or {}
    held = [(src, fixed[name]) for name, src in zip(c.fixed, c.fixed_sources) if name in fixed]
    for source, th in [*held, *zip(c.sources, theta)]:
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


# --- scenario sections <-> model-file entries ---------------------------------------------------------------
def section_entries(e: Effect, c: Candidate, section: Mapping[str, Any], n_rotors: int
                    ) -> list[tuple[int | None, dict[str, Any]]]:
    """A scenario section of ``e`` (``model_dump()``) as (rotor, params by result name) entries of candidate
    ``c``, what a model file declares: one entry, or per rotor one for each rotor away from the default."""
    names = c.names()
    params: dict[str, Any] = {}
    for p in e.params:
        if p.shape == "scalar" and p.key in names:
            params[names[p.key]] = section[p.key]
        elif p.shape == "vec3":
            params |= {names[f"{p.key}.{a}"]: v for a, v in zip(AXES, section[p.key]) if f"{p.key}.{a}" in names}
        elif p.shape == "rotor" and p.key in names:
            return [(i + 1, {names[p.key]: v}) for i, v in enumerate(section[p.key][:n_rotors])
                    if v != p.component_default()]
    return [(None, params)]


def fold_entry(e: Effect, c: Candidate, sections: dict[str, dict[str, Any]], params: Mapping[str, float],
               rotor: int | None, n_rotors: int) -> None:
    """Fold one model-file entry of ``c`` (params by result name) into ``sections[e.name]``, the scenario section
    (the inverse of :func:`section_entries`): the last entry wins, a ``shared`` kind keeps its first, per-rotor
    entries fill their rotor. A vec3 component the entry lacks is 0."""
    if c.per == "rotor" and (rotor is None or rotor > n_rotors):
        return
    if c.shared and e.name in sections:
        return
    names = c.names()
    section: dict[str, Any] = sections.get(e.name, {}) if c.per == "rotor" else {}
    section["enabled"] = True
    for p in e.params:
        name = names.get(p.key)
        if p.shape == "scalar" and name in params:
            section[p.key] = params[name]  # type: ignore[index]
        elif p.shape == "vec3" and any(f"{p.key}.{a}" in names for a in AXES):
            section[p.key] = [params.get(names.get(f"{p.key}.{a}", ""), 0.0) for a in AXES]
        elif p.shape == "rotor" and name is not None and rotor is not None:
            seq = section.setdefault(p.key, [p.component_default()] * n_rotors)
            seq[rotor - 1] = params.get(name, p.component_default())
    sections[e.name] = section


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
        found = ", ".join(f"{c.name} ({', '.join(c.params)}" + (f"; held: {', '.join(c.fixed)})" if c.fixed else ")")
                          for c in e.candidates) or "—"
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
