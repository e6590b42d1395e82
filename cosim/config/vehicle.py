"""The declared vehicle (DESIGN.md §3 vehicle file): mass, inertia, rotor geometry and limits.

Conventions are DESIGN.md §2: body frame FLU at the centre of mass, rotor force ``f_i >= 0`` along the unit
axis ``a_i``, reaction torque ``-s_i k_tau f_i a_i``, and the allocation ``[F; tau] = G gamma``. The allocation
matrix is computed here, once, so the controllers, the identification tool and the tests agree on it.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

import casadi as ca
import numpy as np
from pydantic import BaseModel, ConfigDict, field_validator, model_validator

from cosim.config.errors import LocatedValueError
from cosim.config.loading import (
    FiniteFloat,
    Pair,
    Vec3,
    check_unit,
    fixed_length,
    load_toml,
    repo_root,
)
from cosim.config.motor import MotorModel
from cosim.physics.params import MAX_ROTORS
from cosim.physics.rigid_body import STANDARD_GRAVITY
from cosim.physics.rotors import allocation_column

#: Relative tolerance of the inertia symmetry check (TOML decimals round-trip exactly, so this is generous).
_SYMMETRY_RTOL = 1e-9

Matrix3 = Annotated[tuple[Vec3, Vec3, Vec3], fixed_length(3)]


def _is_number(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


class Rotor(BaseModel):
    """One rotor: hub position and unit thrust axis in the body frame (FLU, m), and its spin direction."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    position: Vec3
    axis: Vec3
    #: +1 counter-clockwise seen from above the rotor (along -axis), -1 clockwise.
    spin: Literal[1, -1]

    @field_validator("spin", mode="before")
    @classmethod
    def _spin_is_int(cls, v: Any) -> Any:
        # Literal[1, -1] alone would accept True and 1.0; a spin is an integer.
        if not isinstance(v, int) or isinstance(v, bool):
            # ValueError, not TypeError: pydantic turns only ValueError into a ValidationError.
            raise ValueError(f"spin must be the integer 1 or -1 (got {v!r})")
        return v

    @field_validator("axis")
    @classmethod
    def _axis_is_unit(cls, v: Vec3) -> Vec3:
        check_unit(v, "axis")
        return v


class Vehicle(BaseModel):
    """A multirotor as declared by its vehicle file; frozen so one loaded vehicle can be shared safely."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    mass: FiniteFloat
    #: Inertia about the centre of mass in body axes, kg m². A file may give 3 numbers (diagonal) or a 3x3 list;
    #: it is stored as the full 3x3 matrix.
    inertia: Matrix3
    rotor_radius: FiniteFloat
    #: k_tau, m: reaction torque per unit rotor force.
    torque_coefficient: FiniteFloat
    #: First-order rotor force lag, s.
    rotor_time_constant: FiniteFloat = 0.03
    #: (lower, upper) bound of each rotor force, N.
    force_limits: Pair
    #: In numbering order (DESIGN.md §2: rotor 1 on the first arm counter-clockwise from +x).
    rotors: list[Rotor]
    #: How a flight log's motor commands become rotor forces (:mod:`cosim.config.motor`); optional.
    motor: MotorModel | None = None

    @field_validator("name")
    @classmethod
    def _name_not_blank(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("name must not be empty")
        return v

    @field_validator("mass", "rotor_radius", "rotor_time_constant")
    @classmethod
    def _positive(cls, v: float) -> float:
        if not v > 0:
            raise ValueError(f"must be > 0 (got {v!r})")
        return v

    @field_validator("torque_coefficient")
    @classmethod
    def _non_negative(cls, v: float) -> float:
        if not v >= 0:
            raise ValueError(f"must be >= 0 (got {v!r})")
        return v

    @field_validator("force_limits")
    @classmethod
    def _limits_ordered(cls, v: tuple[float, float]) -> tuple[float, float]:
        lo, hi = v
        if not 0 <= lo < hi:
            raise ValueError(f"force_limits must satisfy 0 <= lower < upper (got [{lo!r}, {hi!r}])")
        return v

    @field_validator("inertia", mode="before")
    @classmethod
    def _diagonal_to_matrix(cls, v: Any) -> Any:
        if isinstance(v, (list, tuple)) and len(v) == 3 and all(isinstance(row, (list, tuple)) for row in v):
            return v  # a 3x3 list: element types and row lengths are checked by pydantic
        if isinstance(v, (list, tuple)) and len(v) == 3 and not any(isinstance(x, (list, tuple)) for x in v):
            for i, x in enumerate(v):
                if not _is_number(x) or not math.isfinite(x):
                    raise LocatedValueError((i,), f"must be a finite number (got {x!r})")
            a, b, c = v
            return ((a, 0.0, 0.0), (0.0, b, 0.0), (0.0, 0.0, c))
        raise ValueError("inertia must be 3 numbers (the diagonal) or a 3x3 list of numbers")

    @field_validator("inertia")
    @classmethod
    def _spd(cls, v: Matrix3) -> Matrix3:
        j = np.array(v, dtype=float)
        scale = float(np.max(np.abs(j)))
        asym = float(np.max(np.abs(j - j.T)))
        if not asym <= _SYMMETRY_RTOL * scale:
            raise ValueError(f"inertia must be symmetric (largest |J - J^T| entry {asym:.3g})")
        eig: np.ndarray = np.zeros(3)
        if scale > 0:  # scale before solving so that huge (finite) entries cannot overflow
            with np.errstate(all="ignore"):
                try:
                    eig = np.linalg.eigvalsh(j / scale) * scale
                except np.linalg.LinAlgError:
                    eig = np.full(3, np.nan)
        if not (np.all(np.isfinite(eig)) and float(eig.min()) > 0):
            raise ValueError(
                "inertia must be positive definite (eigenvalues " + ", ".join(f"{e:.6g}" for e in eig) + ")"
            )
        return v

    @field_validator("rotors")
    @classmethod
    def _rotor_count(cls, v: list[Rotor]) -> list[Rotor]:
        if not 1 <= len(v) <= MAX_ROTORS:
            raise ValueError(f"a vehicle needs 1 to {MAX_ROTORS} rotors (MAX_ROTORS), this one has {len(v)}")
        return v

    @model_validator(mode="after")
    def _motor_order(self) -> Vehicle:
        order = self.motor.order if self.motor is not None else None
        if order is not None and sorted(order) != list(range(1, len(self.rotors) + 1)):
            raise LocatedValueError(("motor", "order"), f"must list each firmware motor 1..{len(self.rotors)} "
                                    f"once, one per rotor (got {order})")
        return self

    @property
    def n_rotors(self) -> int:
        """Number of rotors n (columns of the allocation matrix)."""
        return len(self.rotors)

    @property
    def inertia_matrix(self) -> np.ndarray:
        """Inertia J as a fresh (3, 3) float array, kg m²."""
        return np.array(self.inertia, dtype=float)

    @property
    def allocation_matrix(self) -> np.ndarray:
        """G (6, n): body wrench [F; tau] = G gamma (DESIGN.md §2), from the one physics source."""
        columns = [
            allocation_column(ca.DM(r.position), ca.DM(r.axis), float(r.spin), self.torque_coefficient)
            for r in self.rotors
        ]
        return np.array(ca.horzcat(*columns), dtype=float)

    def hover_forces(self) -> np.ndarray:
        """Rotor forces (n,) holding level hover: the least-norm gamma with G gamma = [0, 0, m g, 0, 0, 0].

        If the vehicle cannot produce that wrench exactly (G rank-deficient in a needed direction) this is the
        least-squares compromise; it does not check ``force_limits``.
        """
        wrench = np.array([0.0, 0.0, self.mass * STANDARD_GRAVITY, 0.0, 0.0, 0.0])
        gamma, *_ = np.linalg.lstsq(self.allocation_matrix, wrench, rcond=None)
        return np.asarray(gamma, dtype=float)


def load_vehicle(path: str | Path) -> Vehicle:
    """Load and validate a vehicle file; any problem raises ConfigError naming the file and field."""
    return load_toml(path, Vehicle)


def default_vehicle_path() -> Path:
    """The DESIGN.md §2 default vehicle, ``scenarios/vehicles/fiberthex.toml`` in the repository."""
    return repo_root() / "scenarios" / "vehicles" / "fiberthex.toml"
