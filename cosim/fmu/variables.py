"""The FMU's variables, derived from the parameter table and the plant's signal names (nothing typed twice).

Value references are per base type, in this order for Reals: parameters (in PARAMS order, hidden ones
skipped), initial-state parameters, ``solver_step_max``, inputs ``f_cmd[i]``, outputs, measured outputs.
The C layer relies on "every Real vr below the first input is a parameter".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from cosim.physics.params import MAX_ROTORS, PARAM_INDEX, PARAMS, ParamSpec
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


def _initial_start(name: str) -> float:
    return 1.0 if name == "initial.qw" else 0.0


def build_variables() -> list[Variable]:
    out: list[Variable] = []
    vr = {"Real": 0, "Integer": 0, "Boolean": 0}

    def add(name: str, t: BaseType, causality: Causality, variability: str, start: float | None,
            description: str = "", unit: str = "", p_index: int = -1, spec: ParamSpec | None = None) -> None:
        out.append(Variable(name, t, vr[t], causality, variability, start, description, unit,  # type: ignore[arg-type]
                            p_index, spec))
        vr[t] += 1

    for spec in PARAMS:
        if spec.kind == "hidden":
            continue
        t: BaseType = "Boolean" if spec.kind == "boolean" else "Real"
        add(spec.name, t, "parameter", spec.variability, spec.default, spec.description, spec.unit,
            PARAM_INDEX[spec.name], spec)
    for name in INITIAL_NAMES:
        add(name, "Real", "parameter", "fixed", _initial_start(name), "initial state of the declared origin")
    add("solver_step_max", "Real", "parameter", "fixed", 1.0e-3, "largest internal RK4 step, s (<= 1 ms)", "s")
    for i in range(1, MAX_ROTORS + 1):
        add(f"f_cmd[{i}]", "Real", "input", "continuous", 0.0, f"commanded force of rotor {i}", "N")
    for name in EXTERNAL_NAMES:
        add(name, "Real", "input", "continuous", 0.0,
            "external wrench on the body (body frame, about the declared origin), held over the step",
            "N" if name[-2] == "f" else "N.m")
    for name in OUTPUT_NAMES:
        add(name, "Real", "output", "continuous", None, "true signal (no noise)")
    for name in MEASURED_NAMES:
        add(f"meas_{name}", "Real", "output", "continuous", None, "measured signal (with sensor noise)")
    add("n_rotors", "Integer", "parameter", "fixed", 6, "number of rotors in use (1..8)")
    add("n_walls", "Integer", "parameter", "fixed", 0, "number of wall planes in use (0..4)")
    add("seed", "Integer", "parameter", "fixed", 0, "seed of turbulence and sensor noise")
    return out


VARIABLES: list[Variable] = build_variables()
BY_NAME: dict[str, Variable] = {v.name: v for v in VARIABLES}
