"""The DO-NMPC's force observer is the thesis's acceleration-based estimator (eq. 4.36) with the
backward-difference acceleration, step for step (controllers/nmpc/observer.py)."""

from __future__ import annotations

import numpy as np

from controllers.nmpc.controller import euler_to_rotation_np
from controllers.nmpc.observer import WrenchObserver
from cosim.config.vehicle import STANDARD_GRAVITY, Vehicle
from cosim.physics.prediction import allocation


def test_momentum_form_equals_eq_4_36_with_backward_difference_acceleration(fiberthex: Vehicle) -> None:
    G = np.asarray(allocation(fiberthex))
    L, h, m = 4.0, 0.004, fiberthex.mass
    obs = WrenchObserver(fiberthex, G, force_gain=L, torque_gain=4.0)
    rng = np.random.default_rng(2)
    f_hat = np.zeros(3)
    v_prev: np.ndarray | None = None
    for _ in range(500):
        # R and γ of tick k: the attitude measured now and the force applied over the last period
        R = euler_to_rotation_np(rng.normal(size=3) * 0.1)
        v, w, gamma = rng.normal(size=3), rng.normal(size=3) * 0.2, 4.5 + rng.normal(size=6)
        obs.update(R, v, w, gamma, h)
        acc = np.zeros(3) if v_prev is None else (v - v_prev) / h  # p̈ ≈ (v_k − v_{k−1}) / h, 0 at the start
        f_hat = f_hat + h * L * (m * acc + m * STANDARD_GRAVITY * np.array([0, 0, 1.0]) - R @ G[0:3] @ gamma - f_hat)
        v_prev = v
        np.testing.assert_allclose(obs.force_world, f_hat, rtol=1e-9, atol=1e-9)


def test_a_known_wrench_is_not_estimated_again(fiberthex: Vehicle) -> None:
    """The GP-DO-NMPC passes the GP's wrench as known: the observer then estimates only what is left of the
    external wrench (here 0.3 N of 1.1 N along x, 0.02 N m of 0.05 N m about z)."""
    G = np.asarray(allocation(fiberthex))
    h, m, J = 0.004, fiberthex.mass, fiberthex.inertia_matrix
    external = np.array([1.1, 0.0, 0.0, 0.0, 0.0, 0.05])  # body frame, level attitude: world = body
    known = np.array([0.8, 0.0, 0.0, 0.0, 0.0, 0.03])
    gamma = np.linalg.lstsq(G, np.array([0, 0, m * STANDARD_GRAVITY, 0, 0, 0]), rcond=None)[0]
    with_known, without = (WrenchObserver(fiberthex, G, force_gain=4.0, torque_gain=4.0) for _ in range(2))
    v, w = np.zeros(3), np.zeros(3)
    for _ in range(1000):  # 4 s, 16 time constants: hover thrust plus the external wrench accelerates the body
        with_known.update(np.eye(3), v, w, gamma, h, known)
        without.update(np.eye(3), v, w, gamma, h)
        v = v + h * external[0:3] / m
        w = w + h * np.linalg.solve(J, external[3:6])
    np.testing.assert_allclose(without.body_wrench(np.eye(3)), external, atol=0.01)
    np.testing.assert_allclose(with_known.body_wrench(np.eye(3)), external - known, atol=0.01)
