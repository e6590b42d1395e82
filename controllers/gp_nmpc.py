"""`python -m controllers.gp_nmpc …`: the NMPC whose prediction model adds a learned GP residual (thesis §5.1).

The GP's posterior mean (all outputs together, from :mod:`cosim.gp.model`) is embedded symbolically in the
discrete dynamics, so the RTI linearisation includes its Jacobian (thesis eq. 5.7, 5.10). It is evaluated once
per shooting node and held over the interval: the residual accelerations a_res (body frame, rotated by R(η)),
ω̇_res add
Δp = ½ a_res dt², Δṗ = a_res dt, Δω = ω̇_res dt to φ(x, u) — M exponentials per output per node instead of
four times that inside every RK4 stage.

The posterior variance is used too (``blend_variance``): at each tick the variance at the current features
gives a weight w = exp(−max_i var_i / blend_variance) ∈ (0, 1] that scales the residual over the horizon, so the
controller falls back toward the nominal model where the GP has seen no data. With noisy targets the predictive
variance is mostly the (constant) noise term, so ``blend_ratio`` uses the latent variance instead, as a fraction
r_i ∈ [0, 1] of each output's prior variance (≈ 0 at the data, → 1 far from it): w = exp(−(max_i r_i / blend_ratio)²).
At most one of the two may be set.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from pydantic import Field, model_validator

from controllers.nmpc.config import NmpcParams
from controllers.nmpc.controller import NMPCController
from cosim.gp.model import GPModel
from cosim.gp.model_file import file_sha256, load_gp
from cosim.physics.rigid_body import euler_to_rotation
from cosim.sdk import Measurement, run_controller
from cosim.sdk.controller import ModelFileRef


class GpNmpcParams(NmpcParams):
    model: str = Field(description="GP model file from `cosim train-gp`")
    blend_variance: float | None = Field(None, gt=0.0, description="variance scale of the nominal fallback")
    blend_ratio: float | None = Field(None, gt=0.0, le=10.0,
                                      description="latent-variance fraction scale of the nominal fallback")

    @model_validator(mode="after")
    def _one_blend(self) -> GpNmpcParams:
        if self.blend_variance is not None and self.blend_ratio is not None:
            raise ValueError("blend_variance and blend_ratio: set at most one")
        return self


def _features(names: list[str], x: Any, u: Any) -> Any:
    pick = []
    for name in names:
        if name in ("px", "py", "pz"):
            pick.append(x["xyz".index(name[1])])
        elif name in ("vx", "vy", "vz"):
            pick.append(x[6 + "xyz".index(name[1])])
        elif name.startswith("gamma"):
            pick.append(x[12 + int(name[5:]) - 1])
        elif name.startswith("u"):
            pick.append(u[int(name[1:]) - 1])
        else:
            raise ValueError(f"GP feature {name!r} is not an NMPC state or input")
    return ca.vertcat(*pick)


class GPNMPCController(NMPCController):
    name = "gp_nmpc"
    params_model = GpNmpcParams

    @classmethod
    def model_files(cls, params: dict[str, Any]) -> list[ModelFileRef]:
        """``model``: the GP model file (refused if it was trained for another vehicle), then the NMPC's own."""
        path = params.get("model")
        own = [ModelFileRef("model", Path(path), load_gp)] if isinstance(path, str) else []
        return own + super().model_files(params)

    def prepare(self, cfg: NmpcParams) -> None:
        assert isinstance(cfg, GpNmpcParams)
        self.gp_path = Path(cfg.model)
        self.gp: GPModel = load_gp(self.gp_path, self.vehicle)
        self._gp_numeric = self.gp.numeric()
        self._gp_ratio = self.gp.numeric_latent_ratio()
        self.gp_weight = 1.0

    @property
    def n_model_params(self) -> int:
        return self.dims.n + 1  # per-rotor disturbance (unused, 0) and the GP weight

    def cache_key(self) -> dict[str, Any]:
        return {**super().cache_key(), "model": "gp", "gp_sha256": file_sha256(self.gp_path)}

    def _residual(self, x: ca.SX, u: ca.SX) -> tuple[ca.SX, ca.SX]:
        """The GP's posterior-mean residual accelerations (world p̈, body ω̇) at (x, u)."""
        mean, _ = self.gp.casadi_mean_and_var(_features(self.gp.feature_names, x, u))
        res = dict(zip(self.gp.target_names, ca.vertsplit(mean), strict=True))
        a_body = ca.vertcat(*(res.get(k, 0) for k in ("ax", "ay", "az")))
        a = euler_to_rotation(x[3:6]) @ a_body  # the GP's translational residual is in the body frame
        alpha = ca.vertcat(*(res.get(k, 0) for k in ("alx", "aly", "alz")))
        return a, alpha

    def prediction_model(self) -> ca.Function:
        n, nx = self.dims.n, self.dims.nx
        nominal = self.prediction().discrete(self.cfg.dt, self.cfg.substeps)
        x, u, d = ca.SX.sym("x", nx), ca.SX.sym("u", n), ca.SX.sym("d", n + 1)
        a, alpha = self._residual(x, u)
        w, dt = d[n], self.cfg.dt
        delta = ca.vertcat(0.5 * a * dt**2, ca.DM.zeros(3), a * dt, alpha * dt, ca.DM.zeros(n))
        x_next = nominal(x, u, d[:n]) + w * delta
        return ca.Function("gp_phi", [x, u, d], [x_next], ["x", "u", "d"], ["x_next"])

    def output_model(self) -> ca.Function:
        """Eq. 4.19's output with the GP residual in its accelerations, as in φ (same expression: the generated
        code evaluates the GP once per node for both)."""
        base = super().output_model()
        if self.cfg.output == "states":
            return base
        n, nx = self.dims.n, self.dims.nx
        x, u, d = ca.SX.sym("x", nx), ca.SX.sym("u", n), ca.SX.sym("d", n + 1)
        a, alpha = self._residual(x, u)
        w = d[n]
        y = base(x, u, d[:n]) + w * ca.vertcat(ca.DM.zeros(9), a, ca.DM.zeros(3), alpha)
        return ca.Function("gp_y", [x, u, d], [y], ["x", "u", "d"], ["y"])

    def model_params(self, m: Measurement, eta: np.ndarray) -> np.ndarray:
        weight = 1.0
        cfg = self.cfg
        assert isinstance(cfg, GpNmpcParams)
        if cfg.blend_variance is not None or cfg.blend_ratio is not None:
            x = np.concatenate([m.p, eta, m.v, m.w, self.gamma])
            s = np.asarray(_features(self.gp.feature_names, ca.DM(x), ca.DM(np.zeros(self.dims.n)))).ravel()
            if cfg.blend_variance is not None:
                _, var = self._gp_numeric(s)
                weight = float(np.exp(-float(np.max(np.asarray(var))) / cfg.blend_variance))
            else:
                assert cfg.blend_ratio is not None
                ratio = float(np.max(np.asarray(self._gp_ratio(s))))
                weight = float(np.exp(-((ratio / cfg.blend_ratio) ** 2)))
        self.gp_weight = weight
        return np.concatenate([np.zeros(self.dims.n), [weight]])


def prebuild(models: list[str], period: float = 0.004, vehicle_path: str | None = None) -> None:
    """Compile (or find cached) the RTI step for each GP model file, so that a run's controller process starts
    within the master's start-up timeout: a large GP's C code can take a minute of gcc."""
    import time

    from cosim.config.vehicle import default_vehicle_path, load_vehicle

    vehicle = load_vehicle(vehicle_path if vehicle_path is not None else default_vehicle_path())
    for model in models:
        start = time.perf_counter()
        GPNMPCController(vehicle, period, {"model": model})
        print(f"gp_nmpc: {model} ready ({time.perf_counter() - start:.1f} s)")


def _prebuild_main(argv: list[str]) -> int:
    """``python -m controllers.gp_nmpc --prebuild MODEL…``."""
    from cosim.config.errors import ConfigError

    if not argv:
        print("error: --prebuild needs at least one GP model file", file=sys.stderr)
        return 2
    try:
        prebuild(argv)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["--prebuild"]:
        raise SystemExit(_prebuild_main(sys.argv[2:]))
    raise SystemExit(run_controller(GPNMPCController))
