"""Corrections of the vehicle itself that identification proposes: not plant effects (the plant has no such
switch; a correction changes the vehicle file), declared here so the effect vocabulary is one list."""

from __future__ import annotations

from cosim.physics.effects import Candidate, Effect, Param

_BIAS = (-1.0e4, 1.0e4)
EFFECTS = (
    Effect("mass_error", 100, "vehicle", "declared mass differs from the true one", fmu_enabled=None,
           candidates=(Candidate("mass_error", ("mass",), signature="specific force along body z [m/s²]",
                                 linear=True),)),
    Effect("inertia_error", 101, "vehicle", "declared inertia (diagonal) differs from the true one", fmu_enabled=None,
           candidates=(Candidate("inertia_error", ("xx", "yy", "zz"), signature="angular acceleration |ω̇| [rad/s²]",
                                 linear=True),)),
    Effect("force_bias", 103, "vehicle", "constant body force", fmu_enabled=None,
           params=tuple(Param(f"f{c}", 0.0, "N", "constant body force", *_BIAS) for c in "xyz"),
           candidates=(Candidate("force_bias", ("fx", "fy", "fz"), ("fx", "fy", "fz"), linear=True),)),
    Effect("torque_bias", 104, "vehicle", "constant body torque", fmu_enabled=None,
           params=tuple(Param(f"t{c}", 0.0, "N.m", "constant body torque", *_BIAS) for c in "xyz"),
           candidates=(Candidate("torque_bias", ("tx", "ty", "tz"), ("tx", "ty", "tz"), linear=True),)),
    Effect("motor_lag", 105, "vehicle", "rotor time constant differs from the declared one", fmu_enabled=None,
           candidates=(Candidate("motor_lag", ("time_constant",),
                                 signature="rate of change of total rotor force [N/s]"),)),
)
