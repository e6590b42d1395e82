"""`python -m controllers.gp_do_nmpc …`: the GP-NMPC with the DO-NMPC's observer on what the GP leaves.

Past the thesis, which compared the two separately: the GP predicts the part of the disturbance that depends on
where the vehicle is (ground, ceiling, wall) — ahead of time, over the horizon —, the observer (thesis §4.4)
estimates the rest (turbulence, anything the GP has not seen) from the measured motion. Only the rest is fed
to the prediction as per-rotor disturbances: the GP's wrench over the last period (its posterior mean at the
last tick's state, times the blending weight) is a known input of the observer's model, beside G γ, so the
observer estimates only what the GP-augmented model lacks and nothing is counted twice.

An earlier version let the observer estimate the total wrench and subtracted the GP's share at the current
state. The observer's estimate lags by its time constant (1/L = 0.25 s), the GP's does not: where the effect
changes fast along the path (edge pass: the ground effect switches within 0.1 s), the difference of the two
was a transient error that the observer fed to the prediction (edge pass z RMS 3.81 mm against the GP-NMPC's
2.62 mm alone).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from controllers.do_nmpc import DoNmpcParams
from controllers.gp_nmpc import GPNMPCController, GpNmpcParams, _features
from controllers.nmpc.controller import euler_to_rotation_np
from controllers.nmpc.observer import HeldWrenchObserver
from cosim.config.vehicle import Vehicle
from cosim.sdk import Measurement, run_controller


class GpDoNmpcParams(GpNmpcParams, DoNmpcParams):
    """The GP-NMPC's parameters and the observer's (gains, hold time)."""


class GPDONMPCController(GPNMPCController):
    name = "gp_do_nmpc"
    params_model = GpDoNmpcParams  # type: ignore[assignment]  # mypy rejects the two-base subclass here

    def __init__(self, vehicle: Vehicle, period: float, params: dict[str, Any]) -> None:
        super().__init__(vehicle, period, params)
        cfg = self.cfg
        assert isinstance(cfg, GpDoNmpcParams)
        self.observer = HeldWrenchObserver(vehicle, self.G, cfg.force_gain, cfg.torque_gain, cfg.hold_time)
        names = self.gp.target_names
        self._acc_rows = [names.index(k) if k in names else -1 for k in ("ax", "ay", "az")]
        self._alpha_rows = [names.index(k) if k in names else -1 for k in ("alx", "aly", "alz")]
        self._gp_applied = np.zeros(6)
        self._gp_mean = self.gp.numeric_mean()  # once per tick, for the observer: the mean only

    def _gp_wrench(self, m: Measurement, eta: np.ndarray) -> np.ndarray:
        """The GP's body wrench at the current state: [m a_res (body); J α_res]."""
        x = np.concatenate([m.p, eta, m.v, m.w, self.gamma])
        s = np.asarray(_features(self.gp.feature_names, ca.DM(x), ca.DM(np.zeros(self.dims.n)))).ravel()
        mean = np.asarray(self._gp_mean(s)).ravel()
        acc = np.array([mean[i] if i >= 0 else 0.0 for i in self._acc_rows])
        alpha = np.array([mean[i] if i >= 0 else 0.0 for i in self._alpha_rows])
        return np.concatenate([self.vehicle.mass * acc, self.vehicle.inertia_matrix @ alpha])

    def model_params(self, m: Measurement, eta: np.ndarray) -> np.ndarray:
        params = super().model_params(m, eta)  # [0 (n), GP weight]
        R = euler_to_rotation_np(eta)
        applied = self._gp_applied  # the GP's wrench over the last period, as the prediction had it
        self._gp_applied = self.gp_weight * self._gp_wrench(m, eta)
        if self.observer.tick(R, m.t, m.v, m.w, self.gamma, self.period, applied):
            params[: self.dims.n] = self.observer.rotor_disturbance(R)
        return params


if __name__ == "__main__":
    raise SystemExit(run_controller(GPDONMPCController))
