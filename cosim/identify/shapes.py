"""Shape-free proximity laws: a rotor's thrust gain near a surface as a monotone function of its own distance.

A fixed law (the plant's ``(R/4z)²`` image rotor, a ceiling's ``(R/d)²``) explains a ground effect that decays
exponentially, or saturates close to the floor, only in part. Here the gain is a non-negative combination of
overlapping smooth steps on geometric knots spanning the distances flown (within 6 rotor radii),

    k(d) = Σ_j w_j φ_j(d),   φ_j = 1 − S((d − c_{j−1}) / (c_{j+1} − c_{j−1})),   w_j ≥ 0,

S the cubic smoothstep clipped to [0, 1]. Every φ_j falls monotonically from 1 to 0, so every admissible k is
monotone non-increasing and vanishes beyond the last knot: a monotone spline, linear in w (one Jacobian fits
it), able to follow inverse-square, exponential and saturating laws alike. Each hub sees its own distance:
ground and ceiling change the thrust along the rotor axis at the hub (force and moment, thrust column), a wall
pulls each hub towards it, may cut its thrust, and may tilt each rotor towards it by a hub moment about n × axis
(γ·k_m(d) metres: the disc's flapping under the wall's asymmetric inflow, which no hub force's lever arm
carries). Beside the shape, :func:`named_law` reports the named physical law that best matches it.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

#: Knots c_0 … c_{K+1} (K = 6 bases), geometric between the closest distance flown and the farthest one at
#: which a proximity effect is physical (``MAX_REACH_R`` rotor radii; nothing flown beyond: the last one flown).
N_KNOTS = 8
MIN_REACH_R, MAX_REACH_R = 0.2, 6.0
#: Physical range of the gain at a knot (thrust fraction): a proximity effect is not 150 % of the thrust.
MAX_GAIN = 1.5


def n_bases() -> int:
    return N_KNOTS - 2


def knots_for(distances: np.ndarray, radius: float) -> np.ndarray | None:
    """Knots for the distances flown, or None when too little is flown within reach to fit a shape."""
    d = np.asarray(distances, dtype=float)
    d = d[np.isfinite(d)]
    if len(d) < 20:
        return None
    lo = max(float(np.quantile(d, 0.02)), MIN_REACH_R * radius)
    hi = min(float(np.quantile(d, 0.98)), MAX_REACH_R * radius)
    if hi < 2.0 * lo:
        return None
    return np.geomspace(lo, hi, N_KNOTS)


def _smoothstep(u: Any) -> Any:
    u = ca.fmin(ca.fmax(u, 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


def gain_expr(d: Any, weights: Any, c: np.ndarray) -> Any:
    """k(d) as a CasADi expression (weights: K symbols; c the knots)."""
    out = 0.0
    for j in range(n_bases()):
        out = out + weights[j] * (1.0 - _smoothstep((d - c[j]) / (c[j + 2] - c[j])))
    return out


def gain(d: np.ndarray, weights: np.ndarray, c: np.ndarray) -> np.ndarray:
    """k(d) in numpy."""
    d = np.asarray(d, dtype=float)
    out = np.zeros_like(d)
    for j in range(n_bases()):
        u = np.clip((d - c[j]) / (c[j + 2] - c[j]), 0.0, 1.0)
        out += weights[j] * (1.0 - u * u * (3.0 - 2.0 * u))
    return out


def param_names(prefix: str = "k") -> tuple[str, ...]:
    return tuple(f"{prefix}{j + 1}" for j in range(n_bases()))


def _laws(radius: float) -> dict[str, tuple[Any, list[float], tuple[str, ...]]]:
    def inverse_square(d: np.ndarray, a: float) -> np.ndarray:
        x = (radius / (4.0 * np.maximum(d, 0.3 * radius))) ** 2
        return a * x / (1.0 - x)

    def exponential(d: np.ndarray, a: float, length: float) -> np.ndarray:
        return a * np.exp(-d / max(length, 1e-9))

    def power(d: np.ndarray, a: float, p: float) -> np.ndarray:
        return a * (radius / np.maximum(d, 1e-6)) ** p

    def saturating(d: np.ndarray, a: float, length: float, p: float) -> np.ndarray:
        return a / (1.0 + (np.maximum(d, 0.0) / max(length, 1e-9)) ** p)

    return {"inverse_square (Cheeseman-Bennett)": (inverse_square, [1.0], ("amplitude",)),
            "exponential": (exponential, [0.2, radius], ("amplitude", "length_m")),
            "power": (power, [0.05, 2.0], ("amplitude", "exponent")),
            "saturating": (saturating, [0.2, radius, 4.0], ("amplitude", "length_m", "exponent"))}


def named_law(distances: np.ndarray, weights: np.ndarray, knots: np.ndarray, radius: float) -> dict[str, Any]:
    """The named law closest to the fitted shape on the distances flown: name, parameters, R² against it."""
    from scipy.optimize import curve_fit  # here: scipy.optimize costs ~0.3 s to import, and few logs need it

    d = np.sort(np.asarray(distances, dtype=float))
    d = d[(d > 0) & (d < knots[-1])]
    if len(d) < 10:
        return {}
    y = gain(d, weights, knots)
    ss = float(np.sum((y - y.mean()) ** 2)) or 1e-30
    best: dict[str, Any] = {}
    for name, (fn, p0, names) in _laws(radius).items():
        try:
            popt, _ = curve_fit(fn, d, y, p0=p0, maxfev=2000)
        except (RuntimeError, ValueError):
            continue
        r2 = 1.0 - float(np.sum((fn(d, *popt) - y) ** 2)) / ss
        if not best or r2 > best["r2"]:
            best = {"law": name, "params": {n: float(v) for n, v in zip(names, popt)}, "r2": r2}
    return best


def _hubs(sym: Any, positions: list[np.ndarray]) -> list[Any]:
    return [sym.p + sym.R @ ca.DM(r) for r in positions]


def _thrust_change(positions: list[np.ndarray], axes: list[np.ndarray], forces: list[Any]) -> Any:
    """Body wrench of extra forces along each rotor axis at its hub (the thrust column: no reaction torque)."""
    out = ca.DM.zeros(6)
    for r, a, f in zip(positions, axes, forces):
        out = out + f * ca.DM(np.concatenate([a, np.cross(r, a)]))
    return out


def proximity_builder(pull: bool, positions: list[np.ndarray], axes: list[np.ndarray], knots: np.ndarray,
                      plane: tuple[np.ndarray, np.ndarray], extent: tuple[float, float, float, float] | None = None
                      ) -> Any:
    """(sym, θ) -> body wrench of a shape-free thrust gain near a surface (θ: K weights; a ground or ceiling) or,
    with ``pull``, a pull towards it, a thrust loss and a hub moment tilting each rotor towards it (θ: 3K: pull,
    loss, moment; a wall).

    ``plane`` = (a point, the unit normal pointing to the side flown): each hub's distance is (hub − point)·n.
    """
    point, normal = plane
    K = n_bases()

    def build(sym: Any, th: Any) -> Any:
        hubs = _hubs(sym, positions)
        dist = [ca.dot(h - ca.DM(point), ca.DM(normal)) for h in hubs]
        if not pull:
            forces = []
            for h, d, g in zip(hubs, dist, sym.gamma):
                f = g * gain_expr(d, th, knots)
                if extent is not None:
                    inside = ca.logic_and(ca.logic_and(h[0] >= extent[0], h[0] <= extent[1]),
                                          ca.logic_and(h[1] >= extent[2], h[1] <= extent[3]))
                    f = ca.if_else(inside, f, 0.0)
                forces.append(f)
            return _thrust_change(positions, axes, forces)
        pull_b = sym.R.T @ ca.DM(-normal)
        out = _thrust_change(positions, axes,
                             [-g * gain_expr(d, th[K:2 * K], knots) for d, g in zip(dist, sym.gamma)])
        for r, a, d, g in zip(positions, axes, dist, sym.gamma):
            f = g * gain_expr(d, th[:K], knots) * pull_b
            tilt = g * gain_expr(d, th[2 * K:3 * K], knots) * ca.cross(-pull_b, ca.DM(a))  # about n × a, body
            out = out + ca.vertcat(f, ca.cross(ca.DM(r), f) + tilt)
        return out

    return build
