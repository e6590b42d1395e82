"""The FMU's variables, derived from the parameter table and the plant's signal names (nothing typed twice).

Value references are per base type, in this order for Reals: parameters (in PARAMS order, hidden ones
skipped), initial-state parameters, ``solver_step_max``, inputs ``f_cmd[i]``, outputs, measured outputs.
The C layer relies on "every Real vr below the first input is a parameter".

Start values are the flyable default (:func:`cosim.config.fmu_parameters.flyable_defaults`): the default vehicle
hovering 1 m over the default floor, every effect off, the rotor inputs at its hover forces.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from cosim.config.fmu_parameters import flyable_defaults, hover_commands
from cosim.physics.params import PARAM_INDEX, PARAMS, ParamSpec
from cosim.physics.plant import EXTERNAL_NAMES, INITIAL_NAMES, MEASURED_NAMES, OUTPUT_NAMES

Causality = Literal["parameter", "input", "output"]
BaseType = Literal["Real", "Integer", "Boolean"]


@dataclass(frozen=True)
class Variable:
    name: str
    type: BaseType
    vr: int
    causality: Causality
    variability: Literal["fixed", "tunable", "continuous", "discrete"]
    start: float | None
    description: str = ""
    unit: str = ""
    p_index: int = -1  # slot in the CasADi parameter vector, or -1
    spec: ParamSpec | None = None

    @property
    def bounds(self) -> tuple[float | None, float | None]:
        """(min, max) declared in the model description: a parameter's checked range, else a physical one."""
        if self.spec is not None:
            return self.spec.min, self.spec.max
        return _PHYSICAL_BOUNDS.get(self.name.removeprefix("meas_").removeprefix("true_"), (None, None))


# Ranges that hold by construction (unit quaternion) or are checked by the FMU (counts, step size).
_PHYSICAL_BOUNDS: dict[str, tuple[float | None, float | None]] = {
    **{f"q{c}": (-1.0, 1.0) for c in "wxyz"},
    "solver_step_max": (0.0, 1.0e-3), "n_rotors": (1, 8), "n_walls": (0, 4),
}


_POSE = {
    "px": ("position x", "m"), "py": ("position y", "m"), "pz": ("position z", "m"),
    "qw": ("attitude quaternion w (body to world)", "1"), "qx": ("attitude quaternion x", "1"),
    "qy": ("attitude quaternion y", "1"), "qz": ("attitude quaternion z", "1"),
    "vx": ("velocity x", "m/s"), "vy": ("velocity y", "m/s"), "vz": ("velocity z", "m/s"),
    "wx": ("body rate x", "rad/s"), "wy": ("body rate y", "rad/s"), "wz": ("body rate z", "rad/s"),
}
_FRAME = {"p": "of the declared body origin, world frame", "q": "", "v": "of the declared body origin, world frame",
          "w": "body frame"}
_WRENCH = {"fx": ("force x", "N"), "fy": ("force y", "N"), "fz": ("force z", "N"),
           "tx": ("torque x", "N.m"), "ty": ("torque y", "N.m"), "tz": ("torque z", "N.m")}


def _pose_text(key: str) -> tuple[str, str]:
    what, unit = _POSE[key]
    frame = _FRAME[key[0]]
    return (f"{what}, {frame}" if frame else what), unit


def output_text(name: str) -> tuple[str, str]:
    """(description, unit) of a true or measured output, from its name."""
    if name.startswith("meas_"):
        what, unit = _pose_text(name[5:])
        return f"measured {what} (with sensor noise when noise.enabled)", unit
    if name.startswith("true_"):
        what, unit = _pose_text(name[5:])
        return f"true {what}", unit
    if name.startswith("gamma"):
        return f"actual force of rotor {name[5:]} (lagged, saturated command)", "N"
    effect, component = name.split(".")
    what, unit = _WRENCH[component]
    source = "sum of every effect" if effect == "effects_total" else f"{effect} effect"
    return f"{source}: {what}, body frame, about the declared origin", unit


def _spec_text(spec: ParamSpec) -> tuple[str, str]:
    """A parameter's description and unit; an undescribed x/y/z sibling borrows its x sibling's words."""
    desc, unit = spec.description, spec.unit or ("1" if spec.kind == "real" else "")
    if not desc and spec.name[-2:] in (".y", ".z", "yy", "zz", "xy", "xz", "yz"):
        head = spec.name[:-1] + "x" if spec.name[-2] == "." else spec.name[:-2] + "xx"
        sibling = next((p for p in PARAMS if p.name == head), None)
        desc = f"{sibling.description} ({spec.name.rsplit('.', 1)[1]})" if sibling and sibling.description else ""
    if not desc:
        desc = spec.name.replace("_", " ").replace(".", " ")
    return desc, unit


def _initial_text(name: str) -> tuple[str, str]:
    key = name.split(".", 1)[1]
    if key.startswith("gamma"):
        return f"initial force of rotor {key[5:]}", "N"
    what, unit = _pose_text(key)
    return f"initial {what}", unit


def build_variables() -> list[Variable]:
    out: list[Variable] = []
    vr = {"Real": 0, "Integer": 0, "Boolean": 0}
    start = flyable_defaults()

    def add(name: str, t: BaseType, causality: Causality, variability: str, value: float | None,
            description: str = "", unit: str = "", p_index: int = -1, spec: ParamSpec | None = None) -> None:
        out.append(Variable(name, t, vr[t], causality, variability, value, description, unit,  # type: ignore[arg-type]
                            p_index, spec))
        vr[t] += 1

    for spec in PARAMS:
        if spec.kind == "hidden":
            continue
        t: BaseType = "Boolean" if spec.kind == "boolean" else "Real"
        add(spec.name, t, "parameter", spec.variability, float(start[spec.name]), *_spec_text(spec),
            PARAM_INDEX[spec.name], spec)
    for name in INITIAL_NAMES:
        add(name, "Real", "parameter", "fixed", float(start[name]), *_initial_text(name))
    add("solver_step_max", "Real", "parameter", "fixed", float(start["solver_step_max"]),
        "largest internal RK4 step (<= 1 ms)", "s")
    for i, force in enumerate(hover_commands(), start=1):
        add(f"f_cmd[{i}]", "Real", "input", "continuous", force,
            f"commanded force of rotor {i} (saturated to [force_min, force_max]); starts at hover", "N")
    for name in EXTERNAL_NAMES:
        what, unit = _WRENCH[name.split(".")[1]]
        add(name, "Real", "input", "continuous", 0.0,
            f"external {what} on the body (body frame, about the declared origin), held over the step", unit)
    for name in OUTPUT_NAMES:
        add(name, "Real", "output", "continuous", None, *output_text(name))
    for name in MEASURED_NAMES:
        add(f"meas_{name}", "Real", "output", "continuous", None, *output_text(f"meas_{name}"))
    add("n_rotors", "Integer", "parameter", "fixed", int(start["n_rotors"]), "number of rotors in use (1..8)")
    add("n_walls", "Integer", "parameter", "fixed", int(start["n_walls"]), "number of wall planes in use (0..4)")
    add("seed", "Integer", "parameter", "fixed", int(start["seed"]), "seed of turbulence and sensor noise")
    return out


VARIABLES: list[Variable] = build_variables()
BY_NAME: dict[str, Variable] = {v.name: v for v in VARIABLES}
