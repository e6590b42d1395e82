"""The NMPC's prediction model (thesis eq. 4.14–4.17), from the one physics source.

State x = [p (3), η (3), ṗ (3), ω (3), γ (n)] (world position and velocity, ZYX Euler angles, body rates,
rotor forces), input u = γ̇ (n). The rigid body and the allocation are the plant's own CasADi code
(cosim.physics.rigid_body, cosim.physics.rotors); what the NMPC leaves out is exactly the environment effects
and the motor lag. Two hooks make the same model serve the other controllers:

- ``d`` (n): per-rotor force disturbances added to γ in the wrench, G (γ + d) — the DO-NMPC feeds the
  observer's estimate here (thesis §4.4.1);
- ``residual``: a function (x, u) -> (Δp̈, Δω̇) added to the accelerations — the GP-NMPC's learned residual.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from cosim.config.vehicle import STANDARD_GRAVITY, Vehicle
from cosim.physics import rigid_body
from cosim.physics.rotors import allocation_column

Residual = Callable[[ca.SX, ca.SX], tuple[ca.SX, ca.SX]]


@dataclass(frozen=True)
class ModelDims:
    n: int  # rotors

    @property
    def nx(self) -> int:
        return 12 + self.n

    @property
    def nu(self) -> int:
        return self.n


def allocation(vehicle: Vehicle) -> ca.DM:
    """G (6 × n) of the declared vehicle, through the plant's allocation_column."""
    cols = [allocation_column(ca.DM(r.position), ca.DM(r.axis), float(r.spin), vehicle.torque_coefficient)
            for r in vehicle.rotors]
    return ca.horzcat(*cols)


def continuous_model(vehicle: Vehicle, residual: Residual | None = None) -> ca.Function:
    """f(x, u, d) -> ẋ for the NMPC state; ``d`` the per-rotor force disturbance."""
    dims = ModelDims(vehicle.n_rotors)
    n = dims.n
    x, u, d = ca.SX.sym("x", dims.nx), ca.SX.sym("u", n), ca.SX.sym("d", n)
    p, eta, v, w, gamma = x[0:3], x[3:6], x[6:9], x[9:12], x[12:]
    G = allocation(vehicle)
    wrench = G @ (gamma + d)
    R = rigid_body.euler_to_rotation(eta)
    acc, omega_dot = rigid_body.newton_euler(R, w, wrench[0:3], wrench[3:6], vehicle.mass,
                                             ca.DM(vehicle.inertia_matrix), STANDARD_GRAVITY)
    if residual is not None:
        d_acc, d_omega_dot = residual(x, u)
        acc, omega_dot = acc + d_acc, omega_dot + d_omega_dot
    xdot = ca.vertcat(v, rigid_body.euler_rates(eta, w), acc, omega_dot, u)
    _ = p
    return ca.Function("nmpc_f", [x, u, d], [xdot], ["x", "u", "d"], ["xdot"])


def discrete_model(f: ca.Function, dt: float, substeps: int = 1) -> ca.Function:
    """φ(x, u, d): explicit RK4 over one shooting interval (thesis eq. 4.17), inputs held."""
    x, u, d = ca.SX.sym("x", f.size1_in(0)), ca.SX.sym("u", f.size1_in(1)), ca.SX.sym("d", f.size1_in(2))
    h = dt / substeps
    xk = x
    for _ in range(substeps):
        k1 = f(xk, u, d)
        k2 = f(xk + 0.5 * h * k1, u, d)
        k3 = f(xk + 0.5 * h * k2, u, d)
        k4 = f(xk + h * k3, u, d)
        xk = xk + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("nmpc_phi", [x, u, d], [xk], ["x", "u", "d"], ["x_next"])


def quaternion_to_euler(q: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (roll, pitch, yaw) of a unit quaternion (w, x, y, z), body -> world."""
    w, x, y, z = q
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])
