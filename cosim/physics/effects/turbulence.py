"""Erratic confined-space turbulence: seeded, band-limited stochastic force and torque.

The thesis's real flights (ch. 3) show proximity disturbances strongest at low frequency and angular-rate
disturbances growing in 40–60 Hz. We shape unit white noise with two filters per channel:

- low frequency (force x/y/z, torque x/y/z): Ornstein–Uhlenbeck, ż = −a z + √(2a) ξ, a = 2π f_c,
  unit stationary variance;
- band-pass (torque x/y/z): z̈ + (ω0/Q) ż + ω0² z = ξ, output √(2 ω0 / Q) ż, unit variance, with
  ω0 = 2π f_0 and Q = f_0 / bandwidth.

ξ is white noise approximated by a standard normal sample w held over an integration step h, ξ = w / √h.
The samples come from the FMU's seeded generator, so a seed fixes the whole disturbance. The filter outputs are
scaled by an intensity that grows near surfaces, σ = σ_base + σ_proximity · Σ_s exp(−d_s / (L R)), d_s the
distance from the body origin to each surface.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import casadi as ca

from cosim.physics.effects import Effect, EffectContext, Param
from cosim.physics.smooth import smooth_max
from cosim.physics.types import Expr

N_STATES = 12  # 6 OU states + 3 × 2 band-pass states
N_WHITE = 9  # 6 OU inputs + 3 band-pass inputs


def filter_derivative(
    z: Expr, white: Expr, h: Expr, corner_hz: Expr, center_hz: Expr, bandwidth_hz: Expr
) -> Expr:
    """ż of the 12 shaping-filter states driven by 9 standard normal samples held over step h."""
    xi = white / ca.sqrt(h)
    a = 2.0 * math.pi * corner_hz
    lf_dot = -a * z[0:6] + ca.sqrt(2.0 * a) * xi[0:6]
    w0 = 2.0 * math.pi * center_hz
    damping = w0 * bandwidth_hz / center_hz  # ω0 / Q
    hf_dot = []
    for c in range(3):
        pos, vel = z[6 + 2 * c], z[7 + 2 * c]
        hf_dot += [vel, -damping * vel - w0**2 * pos + xi[6 + c]]
    return ca.vertcat(lf_dot, *hf_dot)


def filter_outputs(z: Expr, center_hz: Expr, bandwidth_hz: Expr) -> tuple[Expr, Expr, Expr]:
    """(low-frequency force, low-frequency torque, band-pass torque), each unit variance per channel."""
    w0 = 2.0 * math.pi * center_hz
    damping = w0 * bandwidth_hz / center_hz
    hf = ca.vertcat(*(z[7 + 2 * c] for c in range(3))) * ca.sqrt(2.0 * damping)
    return z[0:3], z[3:6], hf


def proximity_weight(distances: list[Expr], active: list[Expr], length: Expr) -> Expr:
    """Σ_s exp(−d_s / length) over the surfaces (distances clipped at 0 from below)."""
    weight = ca.DM(0)
    for d, on in zip(distances, active):
        weight += on * ca.exp(-smooth_max(d, 0.0, 1e-3) / length)
    return weight


def turbulence_wrench(
    z: Expr, weight: Expr, center_hz: Expr, bandwidth_hz: Expr, force_base: Expr, force_prox: Expr,
    torque_base: Expr, torque_prox: Expr, hf_base: Expr, hf_prox: Expr,
) -> Expr:
    lf_force, lf_torque, hf_torque = filter_outputs(z, center_hz, bandwidth_hz)
    force = (force_base + force_prox * weight) * lf_force
    torque = (torque_base + torque_prox * weight) * lf_torque + (hf_base + hf_prox * weight) * hf_torque
    return ca.vertcat(force, torque)


def _term(ctx: EffectContext, v: Mapping[str, Any]) -> Any:
    return turbulence_wrench(ctx.turbulence_state, ctx.turbulence_weight, v["hf_center"], v["hf_bandwidth"],
                             v["force_base"], v["force_proximity"], v["torque_base"], v["torque_proximity"],
                             v["hf_torque_base"], v["hf_torque_proximity"])


_STD = (0.0, 100.0)
EFFECT = Effect(
    "turbulence", 40, "live", "confined-space turbulence: seeded band-limited force and torque, stronger near surfaces",
    params=(
        Param("force_base", 0.02, "N", "std of the low-frequency force far from surfaces", *_STD),
        Param("force_proximity", 0.4, "N", "extra force std at a surface", *_STD),
        Param("torque_base", 0.002, "N.m", "std of the low-frequency torque far from surfaces", *_STD),
        Param("torque_proximity", 0.03, "N.m", "extra low-frequency torque std at a surface", *_STD),
        Param("hf_torque_base", 0.002, "N.m", "std of the band-pass (40-60 Hz) torque, far", *_STD),
        Param("hf_torque_proximity", 0.03, "N.m", "extra band-pass torque std at a surface", *_STD),
        Param("lf_corner", 1.0, "Hz", "corner frequency of the low-frequency part", 0.01, 50.0),
        Param("hf_center", 50.0, "Hz", "centre of the band-pass part", 1.0, 150.0),
        Param("hf_bandwidth", 20.0, "Hz", "-3 dB bandwidth of the band-pass part", 1.0, 150.0),
        Param("proximity_length", 2.0, "1", "decay length of the intensity, in rotor radii", 0.1, 100.0),
    ),
    term=_term, config="Turbulence", deterministic=False,
    reference="thesis ch. 3 (flight data: low-frequency force, 40-60 Hz angular rates)",
)
