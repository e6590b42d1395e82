"""The QP scaling settings of the direct backend (qp_force_scale, qp_rate_scale) change HPIPM's path, not its QP.

A controller whose model believes rotors 3 and 6 push 6 N more plans those rotors onto their 0 N bound (as the
DO-NMPC's plan does in the thesis case); stepped on the same hover measurements, the scaled and unscaled QPs
solved to a tight tolerance give the same plans, and at the default tolerance the scaled ones need fewer
interior-point iterations (HPIPM's fixed warm-start clip of slacks and multipliers acts in the scaled units).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from controllers.nmpc.controller import NMPCController
from cosim.config.errors import ConfigError
from cosim.config.vehicle import Vehicle
from cosim.sdk import Measurement

OFFSETS = np.array([0.0, 0.0, 6.0, 0.0, 0.0, 6.0])
SCALED = {"qp_force_scale": 10.0, "qp_rate_scale": 0.01}
TIGHT = {"qp_tol": 1e-10, "qp_max_iter": 100, "hpipm_mode": "balance"}
PERIOD = 0.004


class _Offset(NMPCController):
    """The nominal NMPC with fixed offsets on rotors 3 and 6 as its model's rotor disturbance."""

    def model_params(self, m: Measurement, eta: np.ndarray) -> np.ndarray:
        return OFFSETS


def _fly(vehicle: Vehicle, params: dict[str, Any], ticks: int = 60) -> tuple[np.ndarray, int, int]:
    """First inputs, total QP iterations and plan nodes on the lower force bound over ``ticks`` hover ticks."""
    c = _Offset(vehicle, PERIOD, params)
    z3 = np.zeros(3)
    u0, iterations, on_bound = [], 0, 0
    for k in range(ticks):
        m = Measurement(k, k * PERIOD, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]), z3, z3,
                        np.array([0.0, 0.0, 1.0]), z3, z3, 0.0, PERIOD, True)
        c.step(m)
        u0.append(c.z[c.s_in["U"]][: c.dims.nu].copy())
        iterations += c.qp_iterations
        gamma = c.z[c.s_in["X"]].reshape(-1, c.dims.nx)[:, 12:]
        on_bound += int(np.sum(gamma < vehicle.force_limits[0] + 1e-3))
    return np.array(u0), iterations, on_bound


def test_scaled_qp_has_the_same_solution(fiberthex: Vehicle) -> None:
    ref, _, on_bound = _fly(fiberthex, TIGHT)
    scaled, _, _ = _fly(fiberthex, {**TIGHT, **SCALED})
    assert on_bound > 1000  # the force bounds are active in the compared plans
    assert np.abs(scaled - ref).max() / np.abs(ref).max() < 1e-8


@pytest.mark.parametrize("scaling", [{"qp_rate_scale": 0.01}, SCALED])
def test_scaled_qp_needs_fewer_iterations(fiberthex: Vehicle, scaling: dict[str, float]) -> None:
    ref, n_ref, _ = _fly(fiberthex, {})
    scaled, n_scaled, _ = _fly(fiberthex, scaling)
    assert n_scaled < 0.8 * n_ref  # measured 193 and 188 against 270
    assert np.abs(scaled - ref).max() / np.abs(ref).max() < 1e-3  # within the QP tolerance's reach


def test_scaling_needs_the_direct_backend(fiberthex: Vehicle) -> None:
    with pytest.raises(ConfigError) as err:
        NMPCController(fiberthex, PERIOD, {"qp_rate_scale": 0.01, "qp_backend": "casadi_conic", "output": "states"})
    assert err.value.field == "--params.qp_rate_scale"
