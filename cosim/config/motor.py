"""The declared motor model: a command as the log holds it -> force per rotor (N).

A vehicle file's optional ``[motor]`` table names the model and its parameters; what the file leaves out is
taken from the firmware's parameters recorded in the log (PX4 ``THR_MDL_FAC``, ``PWM_MAIN_MIN``; ArduPilot
``MOT_THST_EXPO``, ``MOT_SPIN_MIN``, ...). Values in the file win. A parameter in neither is a one-line
ConfigError naming the vehicle file, the field and the log parameter looked for.

Each model is one numpy function of plain arithmetic (:func:`thrust_fraction`, :func:`polynomial_thrust`,
:func:`kf_omega2_thrust`), so the same expressions can later be evaluated on CasADi symbols by the FMU and the
NMPC; :func:`rotor_forces` dispatches on the kind for a log. The ``wrench`` kind is not a per-rotor map: rotor
forces follow from a commanded collective thrust and body torques through the vehicle's allocation matrix, as a
firmware's mixer does (:func:`wrench_forces`).

Kinds:

- ``px4``: a PWM output x normalised between ``pwm_min`` and ``pwm_max`` gives rel = (1 − fac)·x + fac·x²
  (THR_MDL_FAC; PX4's FunctionMotors inverts exactly this, "rel_thrust = factor * x^2 + (1-factor) * x", to turn
  ``actuator_motors`` into outputs), force = rel·max_thrust. A normalised command *is* ``actuator_motors``, the
  thrust fraction before that inversion: force = u·max_thrust (the curve is not applied twice).
- ``ardupilot``: PWM normalised between ``pwm_min`` and ``pwm_max``, then between ``spin_min`` and ``spin_max``
  (MOT_SPIN_*), rel = (1 − expo)·a + expo·a² (MOT_THST_EXPO), force = rel·max_thrust.
- ``polynomial``: Σ c_ij u^i v^j, v = battery voltage / ``voltage_scale`` (vendor fits, e.g. Bitcraze's).
- ``kf_omega2``: k_f ω², ω from RPM or eRPM / ``pole_pairs``.
- ``force``: the log holds N.
- ``wrench``: the log holds collective thrust and body torques only.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from cosim.config.errors import ConfigError
from cosim.config.loading import FiniteFloat

MotorKind = Literal["px4", "ardupilot", "polynomial", "kf_omega2", "force", "wrench"]
CommandUnit = Literal["normalised", "pwm_us", "pwm_counts", "rpm", "erpm", "N"]
_COEFFICIENT = re.compile(r"^c([0-9])([0-9])$")
_RESULT_SCALE = {"N": 1.0, "g": 9.81e-3, "kg": 9.81}

#: Firmware parameters a field may be read from, in the order tried (first found wins).
LOG_PARAMETERS: dict[str, dict[str, tuple[str, ...]]] = {
    "px4": {"thrust_model_factor": ("THR_MDL_FAC",),
            "pwm_min": ("PWM_MAIN_MIN1", "PWM_MAIN_MIN", "PWM_MIN"),
            "pwm_max": ("PWM_MAIN_MAX1", "PWM_MAIN_MAX", "PWM_MAX")},
    "ardupilot": {"thrust_model_factor": ("MOT_THST_EXPO",), "spin_min": ("MOT_SPIN_MIN",),
                  "spin_max": ("MOT_SPIN_MAX",), "pwm_min": ("MOT_PWM_MIN",), "pwm_max": ("MOT_PWM_MAX",)},
}
#: The parameter holding the normalised hover command (a cross-check of max_thrust against the weight).
HOVER_PARAMETERS = ("MPC_THR_HOVER", "MOT_THST_HOVER")


def coefficient_powers(key: str) -> tuple[int, int]:
    """``c<i><j>`` -> (i, j): the powers of u and v it multiplies."""
    m = _COEFFICIENT.match(key)
    if m is None:
        raise ValueError(f"unknown coefficient {key!r} (expected c<i><j>, e.g. c10 for u, c11 for u*v)")
    return int(m.group(1)), int(m.group(2))


def thrust_fraction(u: Any, factor: float) -> Any:
    """PX4's THR_MDL_FAC / ArduPilot's MOT_THST_EXPO curve: relative thrust (1 − f)·u + f·u² of a command u in
    [0, 1]. Plain arithmetic: numpy arrays and CasADi symbols alike."""
    return (1.0 - factor) * u + factor * u * u


def polynomial_thrust(u: Any, v: Any, coefficients: dict[str, float]) -> Any:
    """Σ c_ij u^i v^j (the result in the fit's own unit)."""
    out: Any = 0.0
    for key, c in coefficients.items():
        i, j = coefficient_powers(key)
        out = out + c * u**i * v**j
    return out


def kf_omega2_thrust(speed: Any, kf: float, per_rev: float) -> Any:
    """k_f ω² with ω = speed · 2π / 60 / per_rev (per_rev: 1 for RPM, the pole pairs for eRPM)."""
    omega = speed * (2.0 * math.pi / 60.0) / per_rev
    return kf * omega * omega


class MotorModel(BaseModel):
    """The ``[motor]`` table of a vehicle file. Unknown keys are errors (typos must not pass)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: MotorKind
    #: Unit of the command as the log holds it; default: what the kind usually reads.
    unit: CommandUnit | None = None
    #: Firmware motor number (1-based) of each of our rotors 1..n; default: the firmware's preset.
    order: Annotated[list[int], Field(min_length=1, max_length=8)] | None = None
    #: N per rotor at full command (px4, ardupilot).
    max_thrust: FiniteFloat | None = None
    #: THR_MDL_FAC (px4) or MOT_THST_EXPO (ardupilot), in [0, 1].
    thrust_model_factor: FiniteFloat | None = None
    pwm_min: FiniteFloat | None = None
    pwm_max: FiniteFloat | None = None
    #: ArduPilot's MOT_SPIN_MIN / MOT_SPIN_MAX (fractions of the PWM range).
    spin_min: FiniteFloat | None = None
    spin_max: FiniteFloat | None = None
    #: Full scale of a PWM-count command (Crazyflie: 65535).
    counts_max: FiniteFloat | None = None
    #: ``c<i><j>`` multiplies u^i v^j (polynomial).
    coefficients: dict[str, FiniteFloat] | None = None
    voltage_scale: FiniteFloat = 1.0
    #: Unit of the polynomial's result.
    result_unit: Literal["N", "g", "kg"] = "N"
    #: Commands at or below this (normalised) are motors off: zero force.
    off_below: FiniteFloat = 0.0
    #: k_f, N / (rad/s)² (kf_omega2).
    kf: FiniteFloat | None = None
    pole_pairs: int | None = None
    #: Allowed relative mismatch of n · force(hover command) against the weight before a warning.
    hover_tolerance: FiniteFloat = 0.15

    @field_validator("coefficients")
    @classmethod
    def _coefficient_names(cls, v: dict[str, float] | None) -> dict[str, float] | None:
        if v is not None:
            for key in v:
                coefficient_powers(key)
            if not v:
                raise ValueError("at least one coefficient is needed")
        return v

    @field_validator("max_thrust", "voltage_scale", "counts_max", "kf")
    @classmethod
    def _positive(cls, v: float | None) -> float | None:
        if v is not None and not v > 0:
            raise ValueError(f"must be > 0 (got {v!r})")
        return v

    @field_validator("thrust_model_factor")
    @classmethod
    def _fraction(cls, v: float | None) -> float | None:
        if v is not None and not 0.0 <= v <= 1.0:
            raise ValueError(f"must be in [0, 1] (got {v!r})")
        return v

    @property
    def command_unit(self) -> CommandUnit:
        default: dict[str, CommandUnit] = {"px4": "normalised", "ardupilot": "pwm_us", "polynomial": "normalised",
                                           "kf_omega2": "rpm", "force": "N", "wrench": "N"}
        return self.unit or default[self.kind]


def _needed(model: MotorModel, unit: str) -> list[str]:
    """The parameters the model needs for a command in ``unit``."""
    need = {"px4": ["max_thrust"] + (["thrust_model_factor"] if unit != "normalised" else []),
            "ardupilot": ["max_thrust", "thrust_model_factor", "spin_min", "spin_max"],
            "polynomial": ["coefficients"], "kf_omega2": ["kf"], "force": [], "wrench": []}[model.kind]
    if unit == "pwm_us":
        need += ["pwm_min", "pwm_max"]
    elif unit == "pwm_counts":
        need += ["counts_max"]
    elif unit == "erpm":
        need += ["pole_pairs"]
    return need


@dataclass(frozen=True)
class ResolvedMotor:
    """A motor model with every parameter it needs, and where each came from (for the provenance)."""

    model: MotorModel
    unit: str
    values: dict[str, Any]
    sources: dict[str, str] = field(default_factory=dict)

    def describe(self) -> str:
        parts = [f"{k} {self.values[k]!r} ({self.sources[k]})" for k in self.values]
        return f"{self.model.kind} on {self.unit} commands" + (": " + ", ".join(parts) if parts else "")


def resolve_motor(model: MotorModel, unit: str, firmware: str, log_parameters: dict[str, float],
                  vehicle_path: str | Path | None) -> ResolvedMotor:
    """Fill the model's parameters: the vehicle file's value, else the log's firmware parameter, else a
    ConfigError naming the vehicle file, ``motor.<field>`` and the parameters looked for."""
    if model.unit is not None and model.unit != unit:
        raise ConfigError(f"the vehicle file says unit {model.unit!r} but the log's motor outputs are {unit!r}",
                          path=vehicle_path, field="motor.unit")
    values: dict[str, Any] = {}
    sources: dict[str, str] = {}
    lookup = LOG_PARAMETERS.get(firmware, {})
    for name in _needed(model, unit):
        declared = getattr(model, name)
        if declared is not None:
            values[name], sources[name] = declared, "vehicle file"
            continue
        found = next((p for p in lookup.get(name, ()) if p in log_parameters), None)
        if found is None:
            looked = " or ".join(lookup.get(name, ())) or "none: this firmware does not record it"
            raise ConfigError(f"not in the vehicle file's [motor] table nor in the log (log parameter looked for: "
                              f"{looked})", path=vehicle_path, field=f"motor.{name}")
        values[name], sources[name] = float(log_parameters[found]), f"log {found}"
    return ResolvedMotor(model, unit, values, sources)


def normalised_command(values: np.ndarray, motor: ResolvedMotor) -> np.ndarray:
    """A PWM (µs or counts) or normalised command as u in [0, 1] (clipped)."""
    v = motor.values
    if motor.unit == "pwm_us":
        u = (values - v["pwm_min"]) / (v["pwm_max"] - v["pwm_min"])
    elif motor.unit == "pwm_counts":
        u = values / v["counts_max"]
    else:
        u = np.asarray(values, dtype=float)
    return np.asarray(np.clip(u, 0.0, 1.0))


def rotor_forces(motor: ResolvedMotor, commands: np.ndarray, voltage: np.ndarray | None = None) -> np.ndarray:
    """Rotor forces (N, n) in N from per-rotor commands (N, n) as the log holds them (and the battery voltage
    (N,) for a polynomial in v); negative results clipped to zero, commands at or below ``off_below`` off."""
    kind, v = motor.model.kind, motor.values
    if kind == "wrench":
        raise ValueError("a wrench motor model maps thrust and torques, not per-rotor commands: wrench_forces")
    if kind == "force":
        return np.clip(np.asarray(commands, dtype=float), 0.0, None)
    if kind == "kf_omega2":
        per_rev = float(v["pole_pairs"]) if motor.unit == "erpm" else 1.0
        return np.asarray(kf_omega2_thrust(np.abs(commands), v["kf"], per_rev))
    u = normalised_command(commands, motor)
    if kind == "px4":
        out = (u if motor.unit == "normalised" else thrust_fraction(u, v["thrust_model_factor"])) * v["max_thrust"]
    elif kind == "ardupilot":
        a = np.clip((u - v["spin_min"]) / (v["spin_max"] - v["spin_min"]), 0.0, 1.0)
        out = thrust_fraction(a, v["thrust_model_factor"]) * v["max_thrust"]
    else:
        volts = np.ones(len(u)) if voltage is None else voltage / motor.model.voltage_scale
        out = polynomial_thrust(u, volts[:, None], v["coefficients"]) * _RESULT_SCALE[motor.model.result_unit]
    out = np.clip(np.asarray(out, dtype=float), 0.0, None)
    out[u <= motor.model.off_below] = 0.0
    return out


def wrench_forces(allocation: np.ndarray, thrust: np.ndarray, torques: np.ndarray,
                  limits: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Rotor forces (N, n) from a commanded collective thrust (N,) along body z and body torques (N, 3), as a
    mixer does: the least-norm least-squares solution of G γ = [0, 0, T, τ] over the rank the rotors give
    (pseudo-inverse), clipped to ``limits``; also the (N, n) mask of clipped entries."""
    wrench = np.zeros((len(thrust), 6))
    wrench[:, 2] = thrust
    wrench[:, 3:6] = torques
    gamma = wrench @ np.linalg.pinv(allocation, rcond=1e-9).T
    clipped = (gamma < limits[0]) | (gamma > limits[1])
    return np.clip(gamma, limits[0], limits[1]), clipped


def hover_check(motor: ResolvedMotor, n_rotors: int, weight: float, log_parameters: dict[str, float],
                hover_estimate: float | None = None) -> list[str]:
    """Warnings where n · force(hover command) is off the declared weight by more than ``hover_tolerance``
    (the firmware's hover parameter, and its in-flight hover-thrust estimate where the log has one)."""
    if motor.model.kind not in ("px4", "ardupilot"):
        return []
    checks = [(p, float(log_parameters[p])) for p in HOVER_PARAMETERS if p in log_parameters]
    if hover_estimate is not None:
        checks.append(("the hover-thrust estimate", hover_estimate))
    out = []
    for name, hover in checks:
        if motor.unit != "normalised" or not 0.0 < hover < 1.0:
            continue
        total = n_rotors * float(rotor_forces(motor, np.full((1, 1), hover))[0, 0])
        if abs(total / weight - 1.0) > motor.model.hover_tolerance:
            out.append(f"motor model: {n_rotors} rotors at {name} {hover:.3g} give {total:.3g} N, the declared "
                       f"weight is {weight:.3g} N ({total / weight - 1.0:+.0%}): check max_thrust or the mass")
    return out
