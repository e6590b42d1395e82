"""Wall logs whose wall also tilts each rotor towards it (a hub moment beyond the lever arm of the hub forces):
the wall cases of :mod:`tests.independent_sim.cases` with ``moment`` set, a few % of γ_i times the arm. Cached
beside the basic cases, flown in their own batch per vehicle."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from tests.independent_sim.cases import DURATION, HEX, QUAD, WALL_H, WALL_Q, Case, cached_log
from tests.independent_sim.sim import Effect

#: Hub moments (m, × γ_i e^(−d/L)): 3 % of the hexarotor's 0.315 m arm, 3 % of the quadrotor's 0.046 m.
HEX_MOMENT, QUAD_MOMENT = 0.0095, 0.0014
_HEX_WALL = {"point": (1.5, 0, 0), "normal": (-1, 0, 0), "pull": 0.06, "thrust_loss": 0.04, "length": 0.2}
_QUAD_WALL = {"point": (1.5, 0, 0), "normal": (-1, 0, 0), "pull": 0.08, "length": 0.04}

CASES: dict[str, Case] = {c.name: c for c in [
    Case("hex_wall_moment", HEX, "wall.toml", WALL_H, [Effect("wall", {**_HEX_WALL, "moment": HEX_MOMENT})],
         frozenset({"wall@wall1"})),
    Case("quad_wall_moment", QUAD, "wall.toml", WALL_Q, [Effect("wall", {**_QUAD_WALL, "moment": QUAD_MOMENT})],
         frozenset({"wall@wall1"})),
    Case("quad_mass_wall_moment", QUAD, "wall.toml", WALL_Q,
         [Effect("mass", {"mass": 0.034}), Effect("wall", {**_QUAD_WALL, "moment": QUAD_MOMENT})],
         frozenset({"mass_error", "wall@wall1"})),
]}


def log_path(name: str) -> Path:
    """The case's log, flying it with every missing case of the same vehicle when not cached."""
    return cached_log(CASES, name, "moment_", DURATION)


def load(name: str) -> pd.DataFrame:
    return pd.read_parquet(log_path(name))
