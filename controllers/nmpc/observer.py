"""Wrench disturbance observer (thesis §4.4), estimating the external force and torque on the body.

Both parts are momentum-based residual observers (De Luca & Mattone 2005 for the torque, thesis eq.
4.38–4.41), which give first-order estimate dynamics ``ŵ̇ = K (w − ŵ)`` without differentiating velocities:

    f̂ = L [ m v(t) − m v(t0) − ∫ (R G_F γ − m g e_z + f̂) dt ]          (world frame)
    τ̂ = K [ J ω(t) − J ω(t0) − ∫ (G_τ γ − ω × J ω + τ̂) dt ]            (body frame)

The thesis's acceleration-based force estimator (eq. 4.36) with the backward-difference p̈ = (v_k − v_{k−1}) / h
is identical step for step: both give f̂_k − f̂_{k−1} = L [m (v_k − v_{k−1}) − h (R G_F γ − m g e₃ + f̂_{k−1})],
here without forming the noisy difference quotient (tests/test_observer.py checks the identity). The estimate
in the body frame, W_B = [Rᵀ f̂; τ̂], is mapped to per-rotor force disturbances d = G⁺ W_B and fed to the
NMPC's prediction (G (γ + d)); it is held at zero for ``hold_time`` while the observer converges.
"""

from __future__ import annotations

import numpy as np

from cosim.config.vehicle import STANDARD_GRAVITY, Vehicle


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b of two 3-vectors, the same products and differences as ``np.cross`` (bit for bit) at a tenth of its
    cost: it runs every tick on the controller's critical path."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


class WrenchObserver:
    def __init__(self, vehicle: Vehicle, allocation: np.ndarray, force_gain: float, torque_gain: float) -> None:
        self.m = vehicle.mass
        self.J = vehicle.inertia_matrix
        self.G = allocation
        self.G_pinv = np.linalg.pinv(allocation)
        self.L, self.K = force_gain, torque_gain
        self._started = False
        self.force_world = np.zeros(3)
        self.torque_body = np.zeros(3)
        self._weight = np.array([0.0, 0.0, self.m * STANDARD_GRAVITY])

    def update(self, R: np.ndarray, v: np.ndarray, w: np.ndarray, gamma: np.ndarray, h: float,
               known: np.ndarray | None = None) -> None:
        """One observer step with the measured attitude R (body→world), velocity, body rates and applied γ.
        ``known``: a body wrench [f; τ] the prediction model already has besides G γ (the GP's), so that the
        estimate is of what the model still lacks."""
        wrench = self.G @ gamma if known is None else self.G @ gamma + known
        momentum, angular = self.m * v, self.J @ w
        if not self._started:
            self._p0, self._l0 = momentum.copy(), angular.copy()
            self._int_f, self._int_t = np.zeros(3), np.zeros(3)
            self._started = True
        self._int_f += (R @ wrench[0:3] - self._weight + self.force_world) * h
        self._int_t += (wrench[3:6] - _cross(w, angular) + self.torque_body) * h
        self.force_world = self.L * (momentum - self._p0 - self._int_f)
        self.torque_body = self.K * (angular - self._l0 - self._int_t)

    def body_wrench(self, R: np.ndarray) -> np.ndarray:
        return np.concatenate([R.T @ self.force_world, self.torque_body])

    def rotor_disturbance(self, R: np.ndarray) -> np.ndarray:
        """Per-rotor force disturbance d with G d = the estimated body wrench (least norm)."""
        return np.asarray(self.G_pinv @ self.body_wrench(R))


class HeldWrenchObserver(WrenchObserver):
    """The observer as the DO- and GP-DO-NMPC use it: updated every tick with the force applied over the last
    period, its estimate trusted only ``hold_time`` after the first tick (thesis §4.4: held while converging)."""

    def __init__(self, vehicle: Vehicle, allocation: np.ndarray, force_gain: float, torque_gain: float,
                 hold_time: float) -> None:
        super().__init__(vehicle, allocation, force_gain, torque_gain)
        self.hold_time = hold_time
        self._t0: float | None = None

    def tick(self, R: np.ndarray, t: float, v: np.ndarray, w: np.ndarray, gamma: np.ndarray, h: float,
             known: np.ndarray | None = None) -> bool:
        """One update at time ``t``; whether the estimate may be used yet."""
        self.update(R, v, w, gamma, h, known)
        if self._t0 is None:
            self._t0 = t
        return t - self._t0 >= self.hold_time
