"""The plant's parameter vector: one ordered table shared by the CasADi model, the FMU and its validation.

Every number the plant needs (vehicle, environment geometry, effect parameters, disturbances) is one entry
here. The CasADi model reads them by name from a symbolic vector ``P``; the FMU build turns each entry into an
FMI variable (Real or Boolean) and a range check in C. Adding a parameter is one line in this file.

Vehicle and environment geometry are ``fixed``; every effect switch and parameter is ``tunable``, so scenario
events can change disturbances mid-run.

Some entries are *hidden*: the FMU computes them from Integer variables (``rotor[i].active`` from
``n_rotors``, ``wall[j].active`` from ``n_walls``) so a user never sets them inconsistently.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import casadi as ca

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


def _rotor_specs(i: int) -> list[ParamSpec]:
    r = f"rotor[{i}]"
    out = [ParamSpec(f"{r}.active", 0.0, kind="hidden", description="1 if i <= n_rotors (set by the FMU)")]
    for c in "xyz":
        out.append(ParamSpec(f"{r}.position.{c}", 0.0, "m", f"rotor hub position {c}, body frame", rotor=i))
    for c in "xyz":
        out.append(ParamSpec(f"{r}.axis.{c}", 1.0 if c == "z" else 0.0, "1", f"unit thrust axis {c}, body", rotor=i))
    out += [
        ParamSpec(f"{r}.spin", 1.0, "1", "+1 counter-clockwise seen from above, -1 clockwise", rotor=i,
                  min=-1.0, max=1.0),
        ParamSpec(f"{r}.efficiency", 1.0, "1", "thrust efficiency (rotor_loss effect): force = efficiency * gamma",
                  variability="tunable", min=0.0, max=2.0, rotor=i),
        ParamSpec(f"{r}.force_offset", 0.0, "N", "constant force added along the axis (force_offset effect)",
                  variability="tunable", min=-100.0, max=100.0, rotor=i),
    ]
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
        # --- effects: switches and parameters ----------------------------------------------------------------
        ParamSpec("rotor_loss.enabled", 1.0, kind="boolean", variability="tunable",
                  description="apply rotor[i].efficiency"),
        ParamSpec("force_offset.enabled", 1.0, kind="boolean", variability="tunable",
                  description="apply rotor[i].force_offset"),
        ParamSpec("com_offset.enabled", 0.0, kind="boolean", variability="tunable",
                  description="shift the true centre of mass"),
        ParamSpec("com_offset.x", 0.0, "m", "true centre of mass in the declared body frame", variability="tunable",
                  min=-1.0, max=1.0),
        ParamSpec("com_offset.y", 0.0, "m", variability="tunable", min=-1.0, max=1.0),
        ParamSpec("com_offset.z", 0.0, "m", variability="tunable", min=-1.0, max=1.0),
        ParamSpec("floor.z", 0.0, "m", "floor height, world"),
        ParamSpec("floor.x_min", -FAR, "m", "floor extent (a platform edge gives partial ground effect)"),
        ParamSpec("floor.x_max", FAR, "m"),
        ParamSpec("floor.y_min", -FAR, "m"),
        ParamSpec("floor.y_max", FAR, "m"),
        ParamSpec("ground.enabled", 0.0, kind="boolean", variability="tunable", description="ground effect"),
        ParamSpec("ground.body_coefficient", 2.0, "1", "K_b of Sanchez-Cuevas 2017 (fuselage term)",
                  variability="tunable", min=0.0, max=20.0),
        ParamSpec("ground.z_min_ratio", 0.5, "1", "saturation height / R (model diverges at z = R/4)",
                  variability="tunable", min=0.3, max=10.0),
        ParamSpec("ceiling.z", FAR, "m", "ceiling height, world (far away if none)"),
        ParamSpec("ceiling.enabled", 0.0, kind="boolean", variability="tunable", description="ceiling effect"),
        ParamSpec("ceiling.gain", 0.1444, "1", "1/K1 of Sanchez-Cuevas 2017 ceiling model (K1 = 6.924)",
                  variability="tunable", min=0.0, max=0.5),
        ParamSpec("ceiling.d_min_ratio", 1.0, "1", "saturation distance / R", variability="tunable",
                  min=0.6, max=10.0),
    ]
    for j in range(1, MAX_WALLS + 1):
        s += _wall_specs(j)
    s += [
        ParamSpec("wall.enabled", 0.0, kind="boolean", variability="tunable", description="wall effect"),
        ParamSpec("wall.attraction", 0.03, "1", "lateral pull toward the wall per unit thrust at d = R",
                  variability="tunable", min=0.0, max=1.0),
        ParamSpec("wall.thrust_loss", 0.03, "1", "thrust loss of a rotor at d = R from a wall",
                  variability="tunable", min=0.0, max=0.5),
        ParamSpec("wall.d_min_ratio", 1.0, "1", "saturation distance / R", variability="tunable",
                  min=0.5, max=10.0),
        ParamSpec("drag.enabled", 0.0, kind="boolean", variability="tunable", description="rotor drag / wind"),
        ParamSpec("drag.coefficient.x", 0.3, "N.s/m", "linear rotor-drag coefficient, body x",
                  variability="tunable", min=0.0, max=100.0),
        ParamSpec("drag.coefficient.y", 0.3, "N.s/m", variability="tunable", min=0.0, max=100.0),
        ParamSpec("drag.coefficient.z", 0.1, "N.s/m", variability="tunable", min=0.0, max=100.0),
        ParamSpec("wind.x", 0.0, "m/s", "steady wind velocity, world", variability="tunable", min=-100, max=100),
        ParamSpec("wind.y", 0.0, "m/s", variability="tunable", min=-100.0, max=100.0),
        ParamSpec("wind.z", 0.0, "m/s", variability="tunable", min=-100.0, max=100.0),
        ParamSpec("turbulence.enabled", 0.0, kind="boolean", variability="tunable",
                  description="confined-space turbulence (seeded)"),
        ParamSpec("turbulence.force_base", 0.02, "N", "std of the low-frequency force far from surfaces",
                  variability="tunable", min=0.0, max=100.0),
        ParamSpec("turbulence.force_proximity", 0.4, "N", "extra force std at a surface",
                  variability="tunable", min=0.0, max=100.0),
        ParamSpec("turbulence.torque_base", 0.002, "N.m", "std of the low-frequency torque far from surfaces",
                  variability="tunable", min=0.0, max=100.0),
        ParamSpec("turbulence.torque_proximity", 0.03, "N.m", "extra low-frequency torque std at a surface",
                  variability="tunable", min=0.0, max=100.0),
        ParamSpec("turbulence.hf_torque_base", 0.002, "N.m", "std of the band-pass (40-60 Hz) torque, far",
                  variability="tunable", min=0.0, max=100.0),
        ParamSpec("turbulence.hf_torque_proximity", 0.03, "N.m", "extra band-pass torque std at a surface",
                  variability="tunable", min=0.0, max=100.0),
        ParamSpec("turbulence.lf_corner", 1.0, "Hz", "corner frequency of the low-frequency part",
                  variability="tunable", min=0.01, max=50.0),
        ParamSpec("turbulence.hf_center", 50.0, "Hz", "centre of the band-pass part", variability="tunable",
                  min=1.0, max=150.0),
        ParamSpec("turbulence.hf_bandwidth", 20.0, "Hz", "-3 dB bandwidth of the band-pass part",
                  variability="tunable", min=1.0, max=150.0),
        ParamSpec("turbulence.proximity_length", 2.0, "1", "decay length of the intensity, in rotor radii",
                  variability="tunable", min=0.1, max=100.0),
        ParamSpec("noise.enabled", 0.0, kind="boolean", variability="tunable",
                  description="seeded sensor noise on the meas_* outputs"),
        ParamSpec("noise.position", 5.0e-4, "m", "position noise std", variability="tunable", min=0.0, max=10.0),
        ParamSpec("noise.attitude", 2.0e-3, "rad", "attitude noise std (small rotation)", variability="tunable",
                  min=0.0, max=1.0),
        ParamSpec("noise.velocity", 5.0e-3, "m/s", "velocity noise std", variability="tunable", min=0.0, max=10.0),
        ParamSpec("noise.angular_rate", 5.0e-3, "rad/s", "angular-rate noise std", variability="tunable",
                  min=0.0, max=10.0),
    ]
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
