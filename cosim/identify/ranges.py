"""Physical ranges of identified parameters: a fit outside its range is a warning, never a silent result.

The fitting bounds are wide (a rotor "efficiency" of 1.3 must be *seen* to be refused); these are the ranges a
real vehicle can have, relative to the declared one where that is what makes sense. Where the plant's parameter
table (:data:`cosim.physics.params.PARAMS`) has a range that is physical rather than numerical it is used.
"""

from __future__ import annotations

import numpy as np

from cosim.config.vehicle import STANDARD_GRAVITY, Vehicle
from cosim.identify import shapes
from cosim.identify.library import Candidate
from cosim.physics.params import PARAM_INDEX, PARAMS

#: Wind indoors or in a test area: beyond this a "wind" is something else (units, a bias, a frame error).
MAX_WIND = 15.0


def _plant_range(name: str) -> tuple[float, float]:
    spec = PARAMS[PARAM_INDEX[name]]
    return (spec.min if spec.min is not None else -np.inf, spec.max if spec.max is not None else np.inf)


def ranges(c: Candidate, vehicle: Vehicle) -> dict[str, tuple[float, float]]:
    """(low, high) per parameter of ``c`` (absent: no physical limit beyond the fitting bounds)."""
    m, weight = vehicle.mass, vehicle.mass * STANDARD_GRAVITY
    arm = float(max(np.linalg.norm(r.position) for r in vehicle.rotors))
    if c.name == "rotor_loss":
        return {"efficiency": (0.05, 1.0)}
    if c.name == "mass_error":
        return {"mass": (0.5 * m, 2.0 * m)}
    if c.name == "com_offset":
        return {"x": (-arm, arm), "y": (-arm, arm)}
    if c.name == "inertia_error":
        J = np.diag(vehicle.inertia_matrix)
        return {k: (0.3 * J[i], 3.0 * J[i]) for i, k in enumerate(("xx", "yy", "zz"))}
    if c.name == "drag_wind":
        coefficient = (0.0, 2.0 * weight)  # N per m/s: drag equal to twice the weight at 1 m/s is not drag
        wind = (-MAX_WIND, MAX_WIND)
        return {**{f"coefficient_{a}": coefficient for a in "xyz"}, **{f"wind_{a}": wind for a in "xyz"}}
    if c.name == "motor_lag":
        return {"time_constant": (0.005, 0.3)}
    if c.name == "force_bias":
        return {k: (-0.3 * weight, 0.3 * weight) for k in ("fx", "fy", "fz")}
    if c.name == "torque_bias":
        return {k: (-0.3 * weight * arm, 0.3 * weight * arm) for k in ("tx", "ty", "tz")}
    if c.variant == "shape":
        return {p: (0.0, shapes.MAX_GAIN) for p in c.params}
    if c.name == "ground":
        return {"body_coefficient": _plant_range("ground.body_coefficient")}
    if c.name == "ceiling":
        return {"gain": _plant_range("ceiling.gain")}
    return {}


def violations(c: Candidate, theta: np.ndarray, stderr: np.ndarray, vehicle: Vehicle) -> list[str]:
    """One line per parameter of ``c`` outside its physical range, '' none."""
    out = []
    limits = ranges(c, vehicle)
    if c.variant == "shape":  # the gain closest to the surface is the sum of the weights
        total = float(np.sum(theta))
        if total > shapes.MAX_GAIN * (2 if c.name == "wall" else 1):
            out.append(f"{c.key}: gain at the surface {total:.3g} above {shapes.MAX_GAIN:g} (thrust fraction)")
        return out
    for name, value, se in zip(c.params, theta, stderr):
        if name not in limits:
            continue
        lo, hi = limits[name]
        if not lo <= value <= hi:
            out.append(f"{c.key}: {name} = {value:.4g} ± {se:.2g} outside its physical range [{lo:.4g}, {hi:.4g}]")
    return out
