"""`python -m controllers.do_nmpc …`: the NMPC fed by a wrench disturbance observer (thesis §4.4)."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import Field

from controllers.nmpc.config import NmpcParams
from controllers.nmpc.controller import NMPCController, euler_to_rotation_np
from controllers.nmpc.observer import HeldWrenchObserver
from cosim.config.vehicle import Vehicle
from cosim.sdk import Measurement, run_controller


class DoNmpcParams(NmpcParams):
    force_gain: float = Field(4.0, gt=0.0, le=100.0, description="observer gain L, 1/s")
    torque_gain: float = Field(4.0, gt=0.0, le=100.0, description="observer gain K_I, 1/s")
    hold_time: float = Field(1.0, ge=0.0, le=60.0, description="s the estimate is held at zero while converging")


class DONMPCController(NMPCController):
    name = "do_nmpc"
    params_model = DoNmpcParams

    def __init__(self, vehicle: Vehicle, period: float, params: dict[str, Any]) -> None:
        super().__init__(vehicle, period, params)
        cfg = self.cfg
        assert isinstance(cfg, DoNmpcParams)
        self.observer = HeldWrenchObserver(vehicle, self.G, cfg.force_gain, cfg.torque_gain, cfg.hold_time)

    def model_params(self, m: Measurement, eta: np.ndarray) -> np.ndarray:
        R = euler_to_rotation_np(eta)
        # The observer sees the force the controller commanded over the last period.
        if not self.observer.tick(R, m.t, m.v, m.w, self.gamma, self.period):
            return np.zeros(self.n_model_params)
        return self.observer.rotor_disturbance(R)


if __name__ == "__main__":
    raise SystemExit(run_controller(DONMPCController))
