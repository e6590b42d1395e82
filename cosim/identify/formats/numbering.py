"""Do the declared numbering and spins reproduce the controller's own torque set-points?

The torques the mapped rotor forces make through the vehicle's allocation, τ = G_τ γ, must follow the torque
set-points the firmware logged (PX4 ``vehicle_torque_setpoint``, normalised: any positive scale per axis), so
the check is a correlation per axis. Roll and pitch decide the numbering: a swapped pair of rotors turns a roll
or pitch correlation weak or negative; all spins reversed turn the yaw correlation negative. When the declared
mapping fails, every rotor permutation and the spin reversal are tried and the one that reproduces the
set-points is named in the refusal (``rotors 1 and 3 swapped``).
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from cosim.config.errors import ConfigError

#: Roll / pitch correlation the declared mapping must reach; below it the mapping is refused.
MIN_CORRELATION = 0.6
#: A yaw correlation below minus this refuses the spins; between it and ``WEAK`` in magnitude: a warning.
SPIN_REFUSAL = 0.6
WEAK = 0.3
#: How much better (summed correlations) another numbering must reproduce the set-points to refuse the declared.
MARGIN = 0.15
#: Set-point standard deviation (relative to its largest magnitude) below which an axis says nothing.
MIN_SPREAD = 1e-3
AXES = ("roll", "pitch", "yaw")


def correlations(torque_rows: np.ndarray, forces: np.ndarray, setpoint: np.ndarray) -> np.ndarray:
    """Pearson correlation per axis of G_τ γ (γ: (N, n), G_τ: (3, n)) with the set-points (N, 3); NaN where an
    axis does not vary."""
    model = forces @ torque_rows.T
    out = np.full(3, np.nan)
    for k in range(3):
        a, b = model[:, k] - model[:, k].mean(), setpoint[:, k] - setpoint[:, k].mean()
        scale = max(float(np.max(np.abs(setpoint[:, k]))), 1e-12)
        if np.std(b) > MIN_SPREAD * scale and np.std(a) > 0:
            out[k] = float(np.sum(a * b) / np.sqrt(np.sum(a * a) * np.sum(b * b)))
    return out


def _fmt(c: np.ndarray) -> str:
    return ", ".join(f"{name} {v:+.2f}" if np.isfinite(v) else f"{name} n/a" for name, v in zip(AXES, c))


def _describe_permutation(perm: tuple[int, ...]) -> str:
    moved = [i for i, j in enumerate(perm) if i != j]
    if len(moved) == 2:
        return f"rotors {moved[0] + 1} and {moved[1] + 1} swapped"
    return "rotor order " + ", ".join(f"rotor {i + 1} <- column of rotor {j + 1}" for i, j in enumerate(perm) if i != j)


def _candidates(n: int) -> list[tuple[int, ...]]:
    """Every permutation of up to 6 rotors; beyond, the declared order and each swapped pair."""
    if n <= 6:
        return list(itertools.permutations(range(n)))
    out = [tuple(range(n))]
    for i, j in itertools.combinations(range(n), 2):
        perm = list(range(n))
        perm[i], perm[j] = j, i
        out.append(tuple(perm))
    return out


def _best_alternative(torque_rows: np.ndarray, forces: np.ndarray, setpoint: np.ndarray
                      ) -> tuple[str, np.ndarray, float]:
    """The permutation (forces of rotor j given to rotor i) and spin sign that reproduce the set-points best:
    its description, correlations and score (the sum over the axes that vary)."""
    best: tuple[float, str, np.ndarray] | None = None
    for perm in _candidates(forces.shape[1]):
        for spin in (1.0, -1.0):
            rows = torque_rows.copy()
            rows[2] *= spin
            c = correlations(rows, forces[:, list(perm)], setpoint)
            score = float(np.nansum(c))
            if best is None or score > best[0] + 1e-9:
                label = _describe_permutation(perm) if perm != tuple(range(len(perm))) else ""
                if spin < 0:
                    label = (label + " and " if label else "") + "every spin reversed"
                best = (score, label or "as declared", c)
    assert best is not None
    return best[1], best[2], best[0]


def check_numbering(allocation: np.ndarray, forces: np.ndarray, setpoint: np.ndarray, source: str,
                    vehicle_path: str | Path | None) -> tuple[str, list[str]]:
    """(provenance line, warnings) for rotor forces (N, n) in our numbering against torque set-points (N, 3) in
    FLU on the same samples. Refused (ConfigError naming the rotors): roll or pitch below ``MIN_CORRELATION``,
    yaw below −``SPIN_REFUSAL``, or another numbering / the spins reversed reproducing the set-points better by
    ``MARGIN`` on the summed correlations (the firmware's own mixer reproduces them to ~1)."""
    rows = allocation[3:6]
    c = correlations(rows, forces, setpoint)
    line = f"numbering check against {source}: correlation {_fmt(c)} ({len(forces)} samples)"
    label, alt, score = _best_alternative(rows, forces, setpoint)
    contradicted = (any(np.isfinite(v) and v < MIN_CORRELATION for v in c[:2])
                    or (np.isfinite(c[2]) and c[2] < -SPIN_REFUSAL)
                    or (label != "as declared" and score > float(np.nansum(c)) + MARGIN))
    if contradicted:
        hint = f"; {label} reproduces them ({_fmt(alt)})" if label != "as declared" else ""
        raise ConfigError(f"the declared rotor numbering and spins do not reproduce the logged torque set-points "
                          f"({source}: {_fmt(c)}){hint}", path=vehicle_path, field="motor.order")
    warnings = []
    if not np.all(np.isfinite(c[:2])):
        warnings.append(f"numbering: the torque set-points ({source}) hardly vary in roll or pitch; the rotor "
                        "numbering could not be checked")
    elif np.isfinite(c[2]) and abs(c[2]) < WEAK:
        warnings.append(f"numbering: the yaw torque from the declared spins follows the logged yaw set-point only "
                        f"weakly (correlation {c[2]:+.2f}); the spins are unconfirmed")
    return line, warnings
