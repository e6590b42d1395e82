"""The nominal NMPC controller process (thesis §4.1): RTI, multiple shooting, ERK4, hpipm, 250 Hz.

Each tick: measured state → x0 = [p, η, ṗ, ω, γ] (γ is the controller's own commanded force, the integral of
its input γ̇), a reference trajectory over the horizon (the master's reference extrapolated with its velocity
and acceleration), one call of the compiled RTI step, and the command γ + h·γ̇₀ for the next period.
"""

from __future__ import annotations

import math
import threading
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from controllers.nmpc.config import NmpcParams, check_model_file, parse, prediction_from_model_file
from controllers.nmpc.hpipm_direct import STATUS_NAN, DirectRti, compile_direct
from controllers.nmpc.output import state_output, thesis_output
from controllers.nmpc.rti import RtiLayout, RtiShape, build_rti, compile_rti
from cosim.bus.messages import STATUS_FAILED, STATUS_OK
from cosim.config.errors import ConfigError
from cosim.config.vehicle import Vehicle
from cosim.physics.numeric import NumericFunction
from cosim.physics.prediction import ModelDims, PredictionModel, allocation, quaternion_to_euler
from cosim.physics.rigid_body import euler_to_rotation
from cosim.sdk import Controller, Measurement
from cosim.sdk.controller import ModelFileRef


class NMPCController(Controller):
    name = "nmpc"
    params_model: type[NmpcParams] = NmpcParams

    def __init__(self, vehicle: Vehicle, period: float, params: dict[str, Any]) -> None:
        super().__init__(vehicle, period, params)
        cfg = parse(self.params_model, params)
        self.cfg = cfg
        self.dims = ModelDims(vehicle.n_rotors)
        self.shape = RtiShape(horizon=cfg.horizon, dt=cfg.dt, substeps=cfg.substeps, hpipm_mode=cfg.hpipm_mode,
                              max_iter=cfg.qp_max_iter, tol=cfg.qp_tol, warm_start=cfg.qp_warm_start,
                              backend=cfg.qp_backend)
        self.G = np.array(allocation(vehicle))
        self.vehicle = vehicle
        self.prepare(cfg)
        self.rti = self._compile(vehicle)
        nx, nu, N = self.dims.nx, self.dims.nu, cfg.horizon
        self.layout = self.rti.layout if isinstance(self.rti, DirectRti) else RtiLayout(nx, nu, N, self.n_model_params)
        self.s_in, self.s_out = self.layout.slices_in(), self.layout.slices_out()
        self.z = np.zeros(self.layout.n_in)
        self.qp_iterations = 0
        self.hover = vehicle.hover_forces()
        if cfg.output == "thesis":  # y = [p, η, ṗ, p̈, ω, ω̇] (eq. 4.19)
            q = np.r_[cfg.q_position, cfg.q_attitude, cfg.q_velocity, cfg.q_acceleration, cfg.q_rate,
                      cfg.q_angular_acceleration]
        else:  # y = x = [p, η, ṗ, ω, γ]
            q = np.r_[cfg.q_position, cfg.q_attitude, cfg.q_velocity, cfg.q_rate, [cfg.q_force] * nu]
        self.z[self.s_in["q"]] = q
        self.z[self.s_in["qN"]] = q * cfg.terminal_factor
        self.z[self.s_in["r"]] = cfg.r_rate
        lo, hi = vehicle.force_limits
        self.z[self.s_in["bounds"]] = [lo, hi, -cfg.force_rate_limit, cfg.force_rate_limit]
        self.gamma = self.hover.copy()
        self._tau = np.arange(N + 1) * cfg.dt
        self._tau2 = self._tau**2
        # Views into z, filled in place every tick: x0, and y_ref with node k's reference in column k.
        self._x0 = self.z[self.s_in["x0"]]
        self._yref = self.z[self.s_in["Yref"]].reshape(N + 1, self.layout.ny or nx).T
        self._initialised = False
        self._warm_up()

    def _warm_up(self, solves: int = 3) -> None:
        """Solve the hover QP a few times before the run and keep HPIPM's duals from it: the first real tick
        otherwise pays for a cold interior-point start, cold caches and lazily bound symbols (measured 2.5–4.5 ms,
        an overrun at tick 0 of every realtime run). The trajectory is re-initialised at the first measurement."""
        z, s = self.z, self.s_in
        x0 = np.r_[np.zeros(12), self.hover]
        yref = np.zeros((self.layout.ny or self.dims.nx, self.cfg.horizon + 1))
        if self.cfg.output == "states":
            yref[12:] = self.hover[:, None]
        z[s["x0"]] = x0
        z[s["X"]] = np.tile(x0, self.cfg.horizon + 1)
        z[s["Yref"]] = yref.ravel(order="F")
        z[s["d"]] = 0.0
        for _ in range(solves):
            try:
                out = np.asarray(self.rti(z)).ravel()
            except RuntimeError:
                break
            if self.layout.duals:
                z[s["lam_a"]], z[s["lam_x"]] = out[self.s_out["lam_a"]], out[self.s_out["lam_x"]]
        for name in ("x0", "X", "U", "Yref", "d"):
            z[s[name]] = 0.0

    @classmethod
    def model_files(cls, params: dict[str, Any]) -> list[ModelFileRef]:
        """``model_file``: an identified model (``cosim identify``'s model.toml) the prediction model takes."""
        path = params.get("model_file")
        return [ModelFileRef("model_file", Path(path), check_model_file)] if isinstance(path, str) else []

    # --- hooks for the DO- and GP-NMPC ---------------------------------------------------------------------
    def prepare(self, cfg: NmpcParams) -> None:
        """Load what the prediction model needs before it is built (the GP-NMPC loads its GP here)."""

    @property
    def n_model_params(self) -> int:
        return self.dims.n

    def model_params(self, m: Measurement, eta: np.ndarray) -> np.ndarray:
        """Parameters of the prediction model this tick (the nominal NMPC: no disturbance)."""
        return np.zeros(self.n_model_params)

    def cache_key(self) -> dict[str, Any]:
        """What determines the compiled code: the nominal and DO-NMPC share one build (same model, same d)."""
        return {"model": "nominal", "vehicle": self.vehicle.model_dump(), "shape": self.shape.__dict__,
                "n_params": self.n_model_params, "output": self.cfg.output,
                **({"identified": self.prediction().digest()} if self.cfg.model_file else {})}

    # --- internals -----------------------------------------------------------------------------------------
    def prediction(self) -> PredictionModel:
        """The model object φ and y are built from: the nominal rigid body; a subclass may include identified
        effects with ``PredictionModel(vehicle).with_effects({...}, environment)``; ``model_file`` does."""
        if self.cfg.model_file is not None:
            return prediction_from_model_file(self.cfg.model_file, self.vehicle)
        return PredictionModel(self.vehicle)

    def prediction_model(self) -> ca.Function:
        """φ(x, u, d) over one shooting interval (the GP-NMPC adds its residual)."""
        return self.prediction().discrete(self.cfg.dt, self.cfg.substeps)

    def output_model(self) -> ca.Function:
        """y(x, u, d), the tracked output: eq. 4.19's accelerations from the same continuous model as φ (the
        GP-NMPC adds its residual to them too), or the states themselves."""
        if self.cfg.output == "states":
            return state_output(self.dims.nx, self.n_model_params, self.dims.nu)
        return thesis_output(self.prediction().continuous())

    def _compile(self, vehicle: Vehicle) -> ca.Function | DirectRti:
        phi = self.prediction_model()
        if self.shape.backend == "hpipm_direct":
            rti = compile_direct(phi, self.output_model(), self.dims, self.shape, self.n_model_params,
                                 self.cache_key())
            self.library = rti.library
            rti.scale(self.cfg.qp_force_scale, self.cfg.qp_rate_scale)
            return rti
        for k in ("qp_force_scale", "qp_rate_scale"):
            if getattr(self.cfg, k) != 1.0:
                raise ConfigError(f'{k} needs qp_backend "hpipm_direct"', field=f"--params.{k}")
        if self.cfg.output != "states":
            raise ConfigError('qp_backend "casadi_conic" tracks the states only: set output = "states"',
                              field="--params.output")
        conic, self.library = compile_rti(build_rti(phi, self.dims, self.shape, self.n_model_params),
                                          self.cache_key())
        return conic

    def _references(self, m: Measurement, yaw: float) -> None:
        """y_ref over the horizon, written into z: the master's reference extrapolated with its velocity and
        acceleration. The other rows (roll, pitch, rates) are references of zero, as _warm_up leaves them."""
        tau, tau2, Yref = self._tau, self._tau2, self._yref
        v, a = m.ref_v[:, None], m.ref_a[:, None]
        Yref[0:3] = m.ref_p[:, None] + v * tau + 0.5 * a * tau2
        Yref[6:9] = v + a * tau
        gap = m.ref_yaw - yaw
        Yref[5] = yaw + math.atan2(math.sin(gap), math.cos(gap))  # nearest equivalent of the reference yaw
        if self.cfg.output == "thesis":
            Yref[9:12] = m.ref_a[:, None]  # p̈ (ω and ω̇ references 0)
        else:
            Yref[12:] = self.hover[:, None]

    def step(self, m: Measurement) -> np.ndarray:
        z, s = self.z, self.s_in
        if m.applied is not None and m.applied.size == self.dims.n:
            # The rotor-force state is what was applied over the last period, not this controller's last proposal:
            # a standby's follows the active controller's, so the first command after a swap moves on from it by
            # one period's rate (bumpless), an observer integrates the forces the plant got, and after a missed
            # deadline (the master held the previous command) the state is the held one. In lockstep, for the
            # active controller, it is its own last command anyway.
            self.gamma = np.array(m.applied, dtype=float)
        eta = quaternion_to_euler(m.q)
        x0 = self._x0
        x0[0:3], x0[3:6], x0[6:9], x0[9:12], x0[12:] = m.p, eta, m.v, m.w, self.gamma
        if not self._initialised:
            z[s["X"]] = np.tile(x0, self.cfg.horizon + 1)
            self._initialised = True
        self._references(m, float(eta[2]))
        z[s["d"]] = self.model_params(m, eta)
        o = self.s_out
        if isinstance(self.rti, DirectRti):
            out = self.rti(z)
            stats = out[o["stats"]]
            self.qp_iterations = int(stats[1])
            if stats[0] >= STATUS_NAN or not np.isfinite(out[o["U"]]).all():
                self.rti.reset()  # HPIPM diverged: drop its dual warm start and hold the plan
                self.status = STATUS_FAILED
                return self.gamma.copy()
        else:
            try:
                out = np.asarray(self.rti(z)).ravel()
            except RuntimeError:
                # HPIPM failed (the generated code reports any non-zero QP status as failure): hold the plan.
                self.status = STATUS_FAILED
                return self.gamma.copy()
            z[s["lam_a"]], z[s["lam_x"]] = out[o["lam_a"]], out[o["lam_x"]]
        z[s["X"]], z[s["U"]] = out[o["X"]], out[o["U"]]
        u0 = out[o["U"]][: self.dims.nu]
        lo, hi = self.vehicle.force_limits
        self.gamma = np.minimum(np.maximum(self.gamma + self.period * u0, lo), hi)  # np.clip's result, cheaper
        self.status = STATUS_OK
        return self.gamma.copy()


def _rotation_function() -> ca.Function:
    eta = ca.SX.sym("eta", 3)
    return ca.Function("R", [eta], [euler_to_rotation(eta)])


_ROTATION = _rotation_function()
_LOCAL = threading.local()


def euler_to_rotation_np(eta: np.ndarray) -> np.ndarray:
    """R(η) from the physics source, evaluated numerically (in place: one evaluator per thread)."""
    rotation = getattr(_LOCAL, "rotation", None)
    if rotation is None:
        rotation = _LOCAL.rotation = NumericFunction(_ROTATION)
    return rotation(eta)
