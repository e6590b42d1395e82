"""Seeded sensor noise on the measured outputs (``meas_*``): additive on position, velocity and rates, a small
rotation on the attitude (cosim.physics.plant.measure)."""

from __future__ import annotations

from cosim.physics.effects import Effect, Param

EFFECT = Effect(
    "noise", 90, "sensor", "seeded sensor noise on the meas_* outputs",
    params=(
        Param("position", 5.0e-4, "m", "position noise std", 0.0, 10.0),
        Param("attitude", 2.0e-3, "rad", "attitude noise std (small rotation)", 0.0, 1.0),
        Param("velocity", 5.0e-3, "m/s", "velocity noise std", 0.0, 10.0),
        Param("angular_rate", 5.0e-3, "rad/s", "angular-rate noise std", 0.0, 10.0),
    ),
    config="SensorNoise", deterministic=False,
)
