"""Physical ranges of identified parameters: a fit outside its range is a warning, never a silent result.

The fitting bounds are wide (a rotor "efficiency" of 1.3 must be *seen* to be refused); these are the ranges a
real vehicle can have, relative to the declared one where that is what makes sense, declared with each effect
(``Candidate.physical`` in ``cosim/physics/effects/``); where an effect's own parameter range is physical rather
than numerical it is used.
"""

from __future__ import annotations

import numpy as np

from cosim.config.vehicle import STANDARD_GRAVITY, Vehicle
from cosim.identify import shapes
from cosim.identify.library import Candidate
from cosim.physics import registry
from cosim.physics.effects import Scale


def scale(vehicle: Vehicle) -> Scale:
    """What the declared ranges are relative to."""
    J = np.diag(vehicle.inertia_matrix)
    arm = float(max(np.linalg.norm(r.position) for r in vehicle.rotors))
    return Scale(vehicle.mass, vehicle.mass * STANDARD_GRAVITY, arm, (float(J[0]), float(J[1]), float(J[2])))


def ranges(c: Candidate, vehicle: Vehicle) -> dict[str, tuple[float, float]]:
    """(low, high) per parameter of ``c`` (absent: no physical limit beyond the fitting bounds): a shape's gains
    are thrust fractions, the rest is declared with the effect (``Candidate.physical``)."""
    if c.variant == "shape":
        return {p: (0.0, shapes.MAX_GAIN) for p in c.params}
    e, d = registry.candidate(c.name)
    if d.physical is None:
        return {}
    if d.physical == "params":
        return {name: (lo, hi) for name, (_, lo, hi) in zip(d.params, registry.candidate_bounds(e, d))}
    return dict(d.physical(scale(vehicle)))


def violations(c: Candidate, theta: np.ndarray, stderr: np.ndarray, vehicle: Vehicle) -> list[str]:
    """One line per parameter of ``c`` outside its physical range, '' none."""
    out = []
    limits = ranges(c, vehicle)
    if c.variant == "shape":  # the gain closest to the surface is the sum of the weights (of each profile)
        total = float(np.sum(theta))
        if total > shapes.MAX_GAIN * (len(c.params) // shapes.n_bases()):
            out.append(f"{c.key}: gain at the surface {total:.3g} above {shapes.MAX_GAIN:g} (thrust fraction)")
        return out
    for name, value, se in zip(c.params, theta, stderr):
        if name not in limits:
            continue
        lo, hi = limits[name]
        if not lo <= value <= hi:
            out.append(f"{c.key}: {name} = {value:.4g} ± {se:.2g} outside its physical range [{lo:.4g}, {hi:.4g}]")
    return out
