"""Harder logs for identify: aggressive figure-8s with a wrong mass or a swinging payload, per-rotor force
offsets, quadratic drag in a steady wind, flights far above the floor, a thrust that sags or steps. Cached beside
the basic cases (:mod:`tests.independent_sim.cases`), flown in their own batch of 30 s flights."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from tests.independent_sim.cases import HEX, QUAD, Case, cached_log
from tests.independent_sim.sim import Effect, Flight

DURATION = 30.0
# figure-8s: x at one period, y at half of it (3-5 m/s², 17-27° tilt), a vertical sine for the specific force
FIG8_H = Flight((0.0, 0.0, 1.4), (1.0, 0.35, 0.3), (3.6, 1.8, 4.0), (0.0, 0.0, 0.0), seed=7)
FIG8_Q = Flight((0.0, 0.0, 1.4), (0.8, 0.3, 0.25), (3.2, 1.6, 3.0), (0.0, 0.0, 0.0), seed=8)
ROOM_H = Flight((0.0, 0.0, 1.1), (0.4, 0.4, 0.5), (9.0, 11.0, 4.0), seed=3)
WINDY_H = Flight((0.0, 0.0, 2.2), (0.9, 0.9, 0.4), (5.0, 6.0, 4.0), seed=9)
HIGH_Q = Flight((0.0, 0.0, 2.2), (0.4, 0.4, 0.6), (5.0, 6.0, 3.0), seed=10)
HIGH_H = Flight((0.0, 0.0, 2.2), (0.6, 0.6, 0.6), (6.0, 7.0, 4.0), seed=11)


def _wind(speed: float) -> Effect:
    return Effect("quadratic_drag", {"coefficient": 0.04, "wind": (0.8 * speed, 0.6 * speed, 0.0)})


CASES: dict[str, Case] = {c.name: c for c in [
    Case("hex_offsets", HEX, "floor.toml", ROOM_H, [Effect("force_offset", {"offsets": {2: 1.5, 4: 2.0}})],
         frozenset({"force_offset[2]", "force_offset[4]"})),
    Case("hex_fig8_mass", HEX, "floor.toml", FIG8_H, [Effect("mass", {"mass": 2.7})], frozenset({"mass_error"})),
    Case("hex_fig8_heavy", HEX, "floor.toml", FIG8_H, [Effect("mass", {"mass": 3.3})], frozenset({"mass_error"})),
    Case("hex_fig8_payload", HEX, "floor.toml", FIG8_H, [Effect("payload", {"mass": 0.8, "length": 0.6})],
         frozenset({"mass_error"})),
    Case("quad_fig8_mass", QUAD, "floor.toml", FIG8_Q, [Effect("mass", {"mass": 0.036})], frozenset({"mass_error"})),
    Case("quad_fig8_payload", QUAD, "floor.toml", FIG8_Q, [Effect("payload", {"mass": 0.011, "length": 0.4})],
         frozenset({"mass_error"})),
    *(Case(f"hex_wind_{v}", HEX, "floor.toml", WINDY_H, [_wind(v)], frozenset({"air_drag"})) for v in (4, 8, 12)),
    Case("hex_high_clean", HEX, "floor.toml", HIGH_H),
    Case("hex_high_mass", HEX, "floor.toml", HIGH_H, [Effect("mass", {"mass": 2.6})], frozenset({"mass_error"})),
    Case("quad_high_clean", QUAD, "floor.toml", HIGH_Q),
    Case("hex_sag", HEX, "floor.toml", ROOM_H, [Effect("thrust_scale", {"rate": 0.003})], frozenset({"thrust_fade"})),
    Case("hex_step", HEX, "floor.toml", ROOM_H, [Effect("thrust_scale", {"step": 0.06, "at": 17.0})]),
]}

#: The true total mass each mass case must give (vehicle and payload).
TRUE_MASS = {"hex_fig8_mass": 2.7, "hex_fig8_heavy": 3.3, "hex_fig8_payload": 3.2, "quad_fig8_mass": 0.036,
             "quad_fig8_payload": 0.043, "hex_high_mass": 2.6}


def log_path(name: str) -> Path:
    """The case's log, flying it with every missing case of the same vehicle when not cached."""
    return cached_log(CASES, name, "robust_", DURATION)


def load(name: str) -> pd.DataFrame:
    return pd.read_parquet(log_path(name))
