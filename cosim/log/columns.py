"""The run log's column schema: unit and description of every ``ticks.parquet`` column (DESIGN.md §3).

Stored in each Parquet field's metadata (keys ``unit`` and ``description``), so a log read by any Parquet tool
explains itself. Units are SI as written in docs (``m``, ``m/s``, ``rad/s``, ``N``, ``N m``, ``s``, ``ms``,
``us``); ``1`` marks a dimensionless number (a quaternion component, a tick count), ``-`` a value that is no
quantity (a flag, a name). A column the recorder writes but this schema does not know is an error
(:class:`UndescribedColumnError`): no column ships without its unit and description.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import pyarrow as pa

from cosim.physics.plant import EFFECTS

#: Version of the run-log layout (manifest.json, ticks.parquet metadata, events.jsonl): bumped on any change a
#: reader must know about. 2: column units and descriptions, strict-JSON events with ``null_reasons``.
SCHEMA_VERSION = 2


class UndescribedColumnError(ValueError):
    """A tick column has no entry in the schema (add its unit and description to cosim/log/columns.py)."""


@dataclass(frozen=True)
class Column:
    unit: str
    description: str


_POSE = {
    "px": ("m", "position x, world frame"), "py": ("m", "position y, world frame"),
    "pz": ("m", "position z, world frame (up)"),
    "qw": ("1", "attitude quaternion w (Hamilton, body to world)"), "qx": ("1", "attitude quaternion x"),
    "qy": ("1", "attitude quaternion y"), "qz": ("1", "attitude quaternion z"),
    "vx": ("m/s", "velocity x, world frame"), "vy": ("m/s", "velocity y, world frame"),
    "vz": ("m/s", "velocity z, world frame"),
    "wx": ("rad/s", "angular velocity x, body frame"), "wy": ("rad/s", "angular velocity y, body frame"),
    "wz": ("rad/s", "angular velocity z, body frame"),
}
_WRENCH = {"fx": ("N", "force x"), "fy": ("N", "force y"), "fz": ("N", "force z"),
           "tx": ("N m", "torque x"), "ty": ("N m", "torque y"), "tz": ("N m", "torque z")}
_FIXED = {
    "t": ("s", "simulated time t = tick * period"),
    "tick": ("1", "integer tick k"),
    "active": ("-", "name of the controller whose command was applied over [t, t + period)"),
    "overrun": ("-", "true where the applied command missed its deadline (realtime) or would have (lockstep)"),
    "solve_ms": ("ms", "the applied command's reported solve time (NaN: no command arrived)"),
    "latency_ms": ("ms", "arrival of the active controller's command after the state's publication"),
    "wall_lag_ms": ("ms", "realtime: publication of the state after its scheduled time (0 in lockstep)"),
    "master_us": ("us", "the master's own work this tick (events, publish, decision, FMU step, recording)"),
    "ref_px": ("m", "reference position x, world frame"), "ref_py": ("m", "reference position y, world frame"),
    "ref_pz": ("m", "reference position z, world frame"), "ref_yaw": ("rad", "reference yaw"),
    "ref_vx": ("m/s", "reference velocity x, world frame"), "ref_vy": ("m/s", "reference velocity y, world frame"),
    "ref_vz": ("m/s", "reference velocity z, world frame"),
}
_ROTOR = re.compile(r"(f|gamma)([1-9][0-9]*)")
_PER_CONTROLLER = {
    "solve_ms": ("ms", "solve time reported by controller {c} for its proposal (NaN: none received)"),
    "latency_ms": ("ms", "arrival of controller {c}'s proposal after the state's publication"),
    "received": ("-", "true where a valid proposal of controller {c} for this tick arrived"),
}


def _base(name: str) -> Column | None:
    if name in _FIXED:
        return Column(*_FIXED[name])
    if name in _POSE:
        unit, what = _POSE[name]
        return Column(unit, f"measured (noisy) {what}, as the controllers saw it at t")
    if name.startswith("true_") and name[5:] in _POSE:
        unit, what = _POSE[name[5:]]
        return Column(unit, f"plant's true {what} at t")
    rotor = _ROTOR.fullmatch(name)
    if rotor:
        i = rotor.group(2)
        if rotor.group(1) == "f":
            return Column("N", f"commanded force of rotor {i}, applied over [t, t + period)")
        return Column("N", f"actual force of rotor {i} at t (after the rotor's lag)")
    effect, _, wrench = name.rpartition("_")
    if effect in EFFECTS and wrench in _WRENCH:
        unit, what = _WRENCH[wrench]
        return Column(unit, f"{what} of the {effect} effect on the vehicle at t, body frame")
    return None


#: Units and descriptions of columns only a particular plant records (e.g. from its FMU's model description).
Described = dict[str, tuple[str, str]]


def column(name: str, described: Described | None = None) -> Column:
    """Unit and description of one tick column (``described`` adds a plant's own); raises
    :class:`UndescribedColumnError` for an unknown one."""
    found = _base(name)
    if found is not None:
        return found
    if described and name in described:
        return Column(*described[name])
    controller, sep, rest = name.rpartition("__")
    if sep and controller:
        rotor = re.fullmatch(r"f([1-9][0-9]*)", rest)
        if rotor:
            return Column("N", f"rotor {rotor.group(1)} force proposed by controller {controller} (shadow mode)")
        if rest in _PER_CONTROLLER:
            unit, what = _PER_CONTROLLER[rest]
            return Column(unit, what.format(c=controller))
    raise UndescribedColumnError(f"tick column {name!r} has no unit and description (add it to cosim/log/columns.py)")


def field(name: str, type_: pa.DataType, described: Described | None = None) -> pa.Field:
    """An Arrow field carrying the column's unit and description in its metadata."""
    spec = column(name, described)
    return pa.field(name, type_, metadata={"unit": spec.unit, "description": spec.description})


def tick_schema(ints: list[str], floats: list[str], bools: list[str], strings: list[str],
                described: Described | None = None) -> pa.Schema:
    """The Arrow schema of ticks.parquet, in the order the parts are read (ints, floats, bools, strings)."""
    fields = [field(c, t, described) for cols, t in ((ints, pa.int64()), (floats, pa.float64()),
                                                     (bools, pa.bool_()), (strings, pa.string())) for c in cols]
    return pa.schema(fields, metadata={"cosim.schema_version": str(SCHEMA_VERSION)})


def units(schema: pa.Schema) -> dict[str, str]:
    """Column -> unit from a ticks.parquet schema (empty string where a foreign file has none)."""
    return {f.name: (f.metadata or {}).get(b"unit", b"").decode() for f in schema}


def descriptions(schema: pa.Schema) -> dict[str, str]:
    return {f.name: (f.metadata or {}).get(b"description", b"").decode() for f in schema}
