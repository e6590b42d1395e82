"""The scenario checks that need the loaded vehicle and environment files: per-rotor effect lists against the
vehicle's rotor count and the plant's ranges, and every position (reference, initial, ``set_reference``)
strictly inside the room."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from cosim.config.environment import Environment
from cosim.config.errors import ConfigError, format_loc
from cosim.config.vehicle import Vehicle
from cosim.physics import registry
from cosim.physics.params import PARAM_INDEX, PARAMS
from cosim.scenario.events import SetEffectEvent, SetReferenceEvent
from cosim.scenario.reference_specs import CircleSpec, HoverSpec, LemniscateSpec, WaypointsSpec
from cosim.scenario.schema import Scenario

__all__ = ["check_against_files"]

#: Samples of a lemniscate checked against the room's surfaces.
_CURVE_SAMPLES = 4096
#: Per-rotor effect lists: (section, key, the plant parameter giving the range of each value).
_PER_ROTOR = tuple((e.name, p.key, p.fmu_name(e.name, i=1)) for e in registry.configurable() for p in e.params
                   if p.shape == "rotor")


def _outside(points: np.ndarray, environment: Environment) -> str | None:
    """Why the first of ``points`` (k, 3) not strictly inside the room is outside, or None if all are inside."""
    for surface in environment.surfaces():
        distance = (points - np.asarray(surface.point)) @ np.asarray(surface.normal)
        k = int(np.argmin(distance))
        if not distance[k] > 0:
            shown = ", ".join(f"{round(float(c), 6) + 0.0:g}" for c in points[k])  # no 6e-17, no -0
            if surface.label == "floor":
                where = f"not above the floor (z = {surface.point[2]:g})"
            elif surface.label == "ceiling":
                where = f"not below the ceiling (z = {surface.point[2]:g})"
            else:
                where = (f"not on the room side of {surface.label} (point {list(surface.point)}, "
                         f"normal {list(surface.normal)})")
            return f"[{shown}] is {where}: signed distance {float(distance[k]):.4g} m"
    return None


def _check_reference(spec: HoverSpec | WaypointsSpec | CircleSpec | LemniscateSpec, environment: Environment,
                     loc: tuple[str | int, ...], path: Path | None) -> None:
    """The whole reference must stay inside the room (a convex set: checking these points suffices)."""
    if isinstance(spec, WaypointsSpec):  # straight segments between the points: name the offending point
        for j, point in enumerate(spec.points):
            why = _outside(np.array([point]), environment)
            if why is not None:
                raise ConfigError(f"waypoint {why}", path=path, field=format_loc((*loc, "points", j)))
        return
    if isinstance(spec, HoverSpec):
        why = _outside(np.array([spec.position]), environment)
        if why is not None:
            raise ConfigError(f"position {why}", path=path, field=format_loc((*loc, "position")))
        return
    if isinstance(spec, CircleSpec):
        # The circle's point nearest a plane: the centre moved by r against the plane's horizontal normal.
        c = np.array(spec.center)
        pts = [c]
        for surface in environment.surfaces():
            n = np.array([surface.normal[0], surface.normal[1], 0.0])
            norm = float(np.linalg.norm(n))
            if norm > 0:
                pts.append(c - spec.radius * n / norm)
        points = np.array(pts)
    else:
        ref = spec.build(0.0)
        ts = np.linspace(0.0, spec.period, _CURVE_SAMPLES, endpoint=False)
        points = np.array([ref.at(float(t)).p for t in ts])
    why = _outside(points, environment)
    if why is not None:
        raise ConfigError(f"the {spec.kind} leaves the room: {why}", path=path, field=format_loc((*loc, "center")))


def _check_rotor_list(values: list[float], n_rotors: int, param: str, loc: tuple[str | int, ...],
                      path: Path | None) -> None:
    """At most one value per rotor, each within the plant's range (the FMU would refuse it mid-run)."""
    if len(values) > n_rotors:
        raise ConfigError(f"{len(values)} values for a vehicle with {n_rotors} rotors", path=path,
                          field=format_loc(loc))
    spec = PARAMS[PARAM_INDEX[param]]
    lo = -math.inf if spec.min is None else spec.min
    hi = math.inf if spec.max is None else spec.max
    unit = f" {spec.unit}" if spec.unit and spec.unit != "1" else ""
    for i, value in enumerate(values):
        if not lo <= value <= hi:
            raise ConfigError(f"must be in [{lo:g}, {hi:g}]{unit} (got {value!r})", path=path,
                              field=format_loc((*loc, i)))


def check_against_files(scenario: Scenario, vehicle: Vehicle, environment: Environment, path: Path | None) -> None:
    """The checks that need the vehicle and the room: rotor counts and positions inside the room."""
    n = vehicle.n_rotors
    for section, key, param in _PER_ROTOR:
        _check_rotor_list(getattr(getattr(scenario.effects, section), key), n, param, ("effects", section, key), path)
    _check_reference(scenario.reference, environment, ("reference",), path)
    why = _outside(np.array([scenario.initial_position]), environment)
    if why is not None:
        raise ConfigError(f"position {why}", path=path, field="initial.position")
    for i, ev in enumerate(scenario.events):
        where = ("events", scenario._file_order[i])
        if isinstance(ev, SetEffectEvent):
            for section, key, param in _PER_ROTOR:
                if ev.effect == section and key in ev.params:
                    _check_rotor_list(ev.params[key], n, param, (*where, "params", key), path)
        elif isinstance(ev, SetReferenceEvent):
            _check_reference(ev.reference, environment, (*where, "reference"), path)
