"""Corrections of the vehicle itself that identification proposes: not plant effects (the plant has no such
switch; a correction changes the vehicle file), declared here so the effect vocabulary is one list."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np

from cosim.physics.effects import Candidate, Effect, EffectContext, Param, Scale, Site

_BIAS = (-1.0e4, 1.0e4)


def _relative(values: Sequence[float]) -> list[tuple[float, float]]:
    """Fitting bounds of a mass or inertia: a fifth to five times the declared value."""
    return [(0.2 * x, 5.0 * x) for x in values]


def _mass_fit(ctx: EffectContext, sig: Any, site: Site, th: Any) -> Any:
    """(m_decl / m − 1) G_F γ: the rotors' force, which makes m sf, read against the declared mass. The same as
    (m_decl − m) sf when nothing else pushes, but the regressor is the rotors' (what the controller set), not the
    measured specific force, which any unmodelled force moves too: a swinging payload's sideways pull is sf_xy =
    T_xy / m, and fitted against sf it reads as a mass near zero on the lateral axes."""
    rotors = sum((g * column[0:3] for g, column in zip(sig.gamma, site.columns)), ca.DM.zeros(3))
    return ca.vertcat((site.mass / th[0] - 1.0) * rotors, ca.DM.zeros(3))


def _inertia_fit(ctx: EffectContext, sig: Any, site: Site, th: Any) -> Any:
    dJ = ca.DM(site.inertia) - ca.diag(th)
    return ca.vertcat(ca.DM.zeros(3), dJ @ sig.wdot + ca.cross(sig.w, dJ @ sig.w))


def _force_fit(ctx: EffectContext, sig: Any, site: Site, th: Any) -> Any:
    return ca.vertcat(th, ca.DM.zeros(3))


def _torque_fit(ctx: EffectContext, sig: Any, site: Site, th: Any) -> Any:
    return ca.vertcat(ca.DM.zeros(3), th)


def _inertia_range(s: Scale) -> dict[str, tuple[float, float]]:
    return {k: (0.3 * s.inertia[i], 3.0 * s.inertia[i]) for i, k in enumerate(("xx", "yy", "zz"))}


def _thrust_rate(s: Any, site: Site) -> Any:
    return np.gradient(s.gamma.sum(axis=1), s.h)


EFFECTS = (
    Effect("mass_error", 100, "vehicle", "declared mass differs from the true one", fmu_enabled=None,
           candidates=(Candidate("mass_error", ("mass",), signature="specific force along body z [m/s²]",
                                 smooth=True, vehicle_field="mass", bounds=_relative, fit=_mass_fit,
                                 trace=lambda s, site: s.sf[:, 2],
                                 physical=lambda s: {"mass": (0.5 * s.mass, 2.0 * s.mass)},
                                 hints=(("force_bias", "fly a climb and a descent (the specific force must change)"),
                                        ("ground", "fly level at several heights, and a climb away from the floor"))),
                       )),
    Effect("inertia_error", 101, "vehicle", "declared inertia (diagonal) differs from the true one", fmu_enabled=None,
           candidates=(Candidate("inertia_error", ("xx", "yy", "zz"), signature="angular acceleration |ω̇| [rad/s²]",
                                 linear=True, vehicle_field="inertia", bounds=_relative, fit=_inertia_fit,
                                 trace=lambda s, site: np.linalg.norm(s.wdot, axis=1), physical=_inertia_range),)),
    Effect("force_bias", 103, "vehicle", "constant body force", fmu_enabled=None,
           params=tuple(Param(f"f{c}", 0.0, "N", "constant body force", *_BIAS) for c in "xyz"),
           candidates=(Candidate("force_bias", ("fx", "fy", "fz"), ("fx", "fy", "fz"), linear=True, bias="force",
                                 via="force_offset", fit=_force_fit,
                                 physical=lambda s: {k: (-0.3 * s.weight, 0.3 * s.weight) for k in ("fx", "fy", "fz")}),
                       )),
    Effect("torque_bias", 104, "vehicle", "constant body torque", fmu_enabled=None,
           params=tuple(Param(f"t{c}", 0.0, "N.m", "constant body torque", *_BIAS) for c in "xyz"),
           candidates=(Candidate("torque_bias", ("tx", "ty", "tz"), ("tx", "ty", "tz"), linear=True, bias="torque",
                                 via="force_offset", fit=_torque_fit,
                                 physical=lambda s: {k: (-0.3 * s.weight * s.arm, 0.3 * s.weight * s.arm)
                                                     for k in ("tx", "ty", "tz")}),)),
    # evaluated by re-lagging the logged commands (cosim.identify.library.MotorLag), not as a symbolic term
    Effect("motor_lag", 105, "vehicle", "rotor time constant differs from the declared one", fmu_enabled=None,
           candidates=(Candidate("motor_lag", ("time_constant",),
                                 signature="rate of change of total rotor force [N/s]",
                                 vehicle_field="rotor_time_constant", bounds=lambda v: [(1e-3, 1.0)],
                                 trace=_thrust_rate, physical=lambda s: {"time_constant": (0.005, 0.3)}),)),
)
