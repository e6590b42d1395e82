"""The plant's parameter vector: one ordered table shared by the CasADi model, the FMU and its validation.

Every number the plant needs (vehicle, environment geometry, effect parameters, disturbances) is one entry
here. The CasADi model reads them by name from a symbolic vector ``P``; the FMU build turns each entry into an
FMI variable (Real or Boolean) and a range check in C. Vehicle and geometry entries are written here; every
effect's switch and parameters come from its declaration in the registry (:mod:`cosim.physics.registry`).

Vehicle and environment geometry are ``fixed``; every effect switch and parameter is ``tunable``, so scenario
events can change disturbances mid-run.

Some entries are *hidden*: the FMU computes them from Integer variables (``rotor[i].active`` from
``n_rotors``, ``wall[j].active`` from ``n_walls``) so a user never sets them inconsistently.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import casadi as ca

from cosim.physics import registry
from cosim.physics.effects import Effect

MAX_ROTORS = 8
MAX_WALLS = 4
FAR = 1.0e9  # "no surface" distance / unbounded floor extent, kept finite so the C code stays NaN-free

Kind = Literal["real", "boolean", "hidden"]
Variability = Literal["fixed", "tunable"]


@dataclass(frozen=True)
class ParamSpec:
    """One plant parameter: FMI name, default, unit, allowed range and whether it may change mid-run."""

    name: str
    default: float
    unit: str = ""
    description: str = ""
    kind: Kind = "real"
    variability: Variability = "fixed"
    min: float | None = None
    max: float | None = None
    min_exclusive: bool = False
    # For per-rotor / per-wall entries: which rotor or wall the range check applies to (checked only if active).
    rotor: int | None = None
    wall: int | None = None
    effect: str | None = None  # the registry effect this parameter belongs to


def _effect_specs(e: Effect, rotor: int | None = None) -> list[ParamSpec]:
    """The plant parameters of one effect: its switch and its scalar/vec3 parameters, or (``rotor`` given) its
    per-rotor parameters for that rotor."""
    out: list[ParamSpec] = []
    if rotor is None and e.fmu_enabled is not None:
        out.append(ParamSpec(e.enabled_name, e.fmu_enabled, kind="boolean", variability="tunable",
                             description=e.summary, effect=e.name))
    for p in e.params:
        if (p.shape == "rotor") != (rotor is not None):
            continue
        comps = [(c, k) for k, c in enumerate("xyz")] if p.shape == "vec3" else [("", 0)]
        for c, k in comps:
            out.append(ParamSpec(p.fmu_name(e.name, c=c, i=rotor or 0), p.component_default(k), p.unit,
                                 p.description if k == 0 else "", variability="tunable", min=p.min, max=p.max,
                                 rotor=rotor, effect=e.name))
    return out


def _rotor_specs(i: int) -> list[ParamSpec]:
    r = f"rotor[{i}]"
    out = [ParamSpec(f"{r}.active", 0.0, kind="hidden", description="1 if i <= n_rotors (set by the FMU)")]
    for c in "xyz":
        out.append(ParamSpec(f"{r}.position.{c}", 0.0, "m", f"rotor hub position {c}, body frame", rotor=i))
    for c in "xyz":
        out.append(ParamSpec(f"{r}.axis.{c}", 1.0 if c == "z" else 0.0, "1", f"unit thrust axis {c}, body", rotor=i))
    out.append(ParamSpec(f"{r}.spin", 1.0, "1", "+1 counter-clockwise seen from above, -1 clockwise", rotor=i,
                         min=-1.0, max=1.0))
    for e in registry.plant_effects():
        out += _effect_specs(e, rotor=i)
    return out


def _wall_specs(j: int) -> list[ParamSpec]:
    w = f"wall[{j}]"
    out = [ParamSpec(f"{w}.active", 0.0, kind="hidden", description="1 if j <= n_walls (set by the FMU)")]
    for c in "xyz":
        out.append(ParamSpec(f"{w}.point.{c}", 0.0, "m", f"a point on wall {j}, world {c}", wall=j))
    for c in "xyz":
        out.append(ParamSpec(f"{w}.normal.{c}", 1.0 if c == "x" else 0.0, "1",
                             f"unit normal {c} pointing into the room", wall=j))
    return out


def _build_specs() -> tuple[ParamSpec, ...]:
    s: list[ParamSpec] = [
        # --- vehicle -------------------------------------------------------------------------------------------
        ParamSpec("mass", 2.4, "kg", "vehicle mass", min=0.0, min_exclusive=True, max=1.0e4),
        ParamSpec("inertia.xx", 0.04, "kg.m2", "inertia about the centre of mass", min=0.0, min_exclusive=True),
        ParamSpec("inertia.yy", 0.0422, "kg.m2", min=0.0, min_exclusive=True),
        ParamSpec("inertia.zz", 0.0827, "kg.m2", min=0.0, min_exclusive=True),
        ParamSpec("inertia.xy", 0.0, "kg.m2"),
        ParamSpec("inertia.xz", 0.0, "kg.m2"),
        ParamSpec("inertia.yz", 0.0, "kg.m2"),
        ParamSpec("rotor_radius", 0.127, "m", "propeller radius R", min=0.0, min_exclusive=True, max=10.0),
        ParamSpec("torque_coefficient", 0.017, "m", "k_tau: reaction torque per unit thrust", min=0.0, max=1.0),
        ParamSpec("rotor_time_constant", 0.03, "s", "first-order lag commanded -> actual force",
                  variability="tunable", min=1.0e-4, max=10.0),
        ParamSpec("force_min", 0.0, "N", "lower rotor force limit (commands are saturated)", min=-1.0e4),
        ParamSpec("force_max", 12.0, "N", "upper rotor force limit", max=1.0e4),
        ParamSpec("gravity", 9.81, "m/s2", "gravitational acceleration, along -z world", min=0.0, max=100.0),
    ]
    for i in range(1, MAX_ROTORS + 1):
        s += _rotor_specs(i)
    s += [
        # --- environment geometry ------------------------------------------------------------------------------
        ParamSpec("floor.z", 0.0, "m", "floor height, world"),
        ParamSpec("floor.x_min", -FAR, "m", "floor extent (a platform edge gives partial ground effect)"),
        ParamSpec("floor.x_max", FAR, "m"),
        ParamSpec("floor.y_min", -FAR, "m"),
        ParamSpec("floor.y_max", FAR, "m"),
        ParamSpec("ceiling.z", FAR, "m", "ceiling height, world (far away if none)"),
    ]
    for j in range(1, MAX_WALLS + 1):
        s += _wall_specs(j)
    for e in registry.plant_effects():  # --- effects: switches and parameters, from the registry ---------------
        s += _effect_specs(e)
    names = [p.name for p in s]
    assert len(names) == len(set(names)), "duplicate parameter names"
    return tuple(s)


PARAMS: tuple[ParamSpec, ...] = _build_specs()
PARAM_INDEX: dict[str, int] = {p.name: k for k, p in enumerate(PARAMS)}
N_PARAMS = len(PARAMS)


def default_vector() -> list[float]:
    """Defaults in vector order (hidden entries 0: no rotor or wall active until the FMU sets them)."""
    return [p.default for p in PARAMS]


class ParamView:
    """Named access to a symbolic (or numeric) parameter vector so the model reads ``P['mass']``, not P[0]."""

    def __init__(self, vector: ca.SX) -> None:
        self.vector = vector

    def __getitem__(self, name: str) -> ca.SX:
        return self.vector[PARAM_INDEX[name]]

    def vec3(self, prefix: str) -> ca.SX:
        return ca.vertcat(*(self[f"{prefix}.{c}"] for c in "xyz"))

    def rotor(self, i: int, field: str) -> ca.SX:
        """Field of rotor ``i`` (0-based here; FMI names are 1-based)."""
        name = f"rotor[{i + 1}].{field}"
        return self.vec3(name) if field in ("position", "axis") else self[name]

    def wall(self, j: int, field: str) -> ca.SX:
        name = f"wall[{j + 1}].{field}"
        return self.vec3(name) if field in ("point", "normal") else self[name]

    def inertia(self) -> ca.SX:
        xx, yy, zz = self["inertia.xx"], self["inertia.yy"], self["inertia.zz"]
        xy, xz, yz = self["inertia.xy"], self["inertia.xz"], self["inertia.yz"]
        return ca.vertcat(ca.horzcat(xx, xy, xz), ca.horzcat(xy, yy, yz), ca.horzcat(xz, yz, zz))


def symbolic() -> ParamView:
    return ParamView(ca.SX.sym("P", N_PARAMS))
