"""NMPC settings from a scenario's ``params`` table, validated (a typo must not silently use a default)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from cosim.config.errors import ConfigError, format_validation_error


class NmpcParams(BaseModel):
    """Horizon and discretisation (compile time), weights and rate bounds (run time)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    horizon: int = Field(20, ge=2, le=200, description="N shooting intervals")
    dt: float = Field(0.02, gt=0.0, le=1.0, description="s per shooting interval")
    substeps: int = Field(1, ge=1, le=10, description="RK4 steps per interval")
    q_position: tuple[float, float, float] = (3000.0, 3000.0, 6000.0)
    q_attitude: tuple[float, float, float] = (30.0, 30.0, 30.0)
    q_velocity: tuple[float, float, float] = (20.0, 20.0, 30.0)
    q_rate: tuple[float, float, float] = (1.0, 1.0, 1.0)
    output: str = Field("thesis", pattern="^(thesis|states)$",
                        description="tracked output: thesis eq. 4.19 [p, η, ṗ, p̈, ω, ω̇], or the states (γ − hover)")
    q_acceleration: tuple[float, float, float] = (1.0, 1.0, 1.0)  # output "thesis": weight of p̈
    q_angular_acceleration: tuple[float, float, float] = (0.01, 0.01, 0.01)  # output "thesis": weight of ω̇
    q_force: float = Field(0.05, ge=0.0, description="output \"states\": weight of γ − hover forces")
    terminal_factor: float = Field(5.0, ge=0.0, description="terminal weight = factor × stage weight")
    r_rate: float = Field(0.002, gt=0.0, description="weight of γ̇")
    force_rate_limit: float = Field(120.0, gt=0.0, description="|γ̇| bound, N/s")
    hpipm_mode: str = Field("speed_abs", pattern="^(speed_abs|speed|balance|robust)$")
    qp_tol: float = Field(1e-6, gt=0.0, le=1e-1, description="HPIPM exit tolerance (speed_abs: on μ)")
    qp_max_iter: int = Field(30, ge=1, le=200)
    qp_warm_start: int = Field(2, ge=0, le=2, description="HPIPM warm start: 0 none, 1 primal, 2 primal-dual")
    qp_force_scale: float = Field(1.0, gt=0.0, le=1e3, description="γ in the QP in units of 1/scale N "
                                  "(1: unscaled); hpipm_direct only")
    qp_rate_scale: float = Field(1.0, gt=0.0, le=1e3, description="γ̇ in the QP in units of 1/scale N/s "
                                 "(1: unscaled); hpipm_direct only")
    qp_backend: str = Field("hpipm_direct", pattern="^(hpipm_direct|casadi_conic)$",
                            description="HPIPM driven directly, or through CasADi's conic plugin")
    model_file: str | None = Field(None, description="augmented model written by `cosim identify` (model.toml): "
                                   "its effects and vehicle corrections join the prediction model")


def check_model_file(path: Path, vehicle: Any) -> None:
    """``model_file`` as the master's preflight checks it: it loads as an augmented model (ConfigError naming
    the file and field otherwise), without building the prediction model."""
    from cosim.config.model_file import load_model_file

    load_model_file(path)


def prediction_from_model_file(path: str, vehicle: Any) -> Any:
    """The registry's prediction model with an identified model's effects (the plant's own terms, fitted
    parameters) and its vehicle corrections; ConfigError naming the file when it cannot be read."""
    from cosim.config.model_file import augmented_vehicle, load_model_file, model_effects
    from cosim.physics.prediction import PredictionModel
    from cosim.physics.registry import deterministic

    model = load_model_file(path)
    corrected = augmented_vehicle(model, vehicle)
    sections = model_effects(model, corrected).model_dump()
    allowed = {e.name for e in deterministic()}
    effects = {name: {k: v for k, v in sec.items() if k != "enabled"} for name, sec in sections.items()
               if name in allowed and isinstance(sec, dict) and sec.get("enabled")}
    return PredictionModel(corrected).with_effects(effects, model.environment)


def parse(model: type[BaseModel], params: dict[str, Any]) -> Any:
    try:
        return model(**params)
    except ValidationError as exc:
        err = format_validation_error(None, exc, model)
        raise ConfigError(err.message, field=f"--params.{err.field}" if err.field else "--params") from None
