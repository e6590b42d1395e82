"""The test logs: each single effect on a hexarotor and a quadrotor, two-effect combinations, a clean log near
surfaces. Logs are cached by a hash of this package's source (``build/identify-logs/<hash>/``): one vehicle's
cases are flown together in one batch the first time."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from tests.independent_sim.sim import Effect, Flight, simulate

REPO = Path(__file__).resolve().parents[2]
VEHICLES = REPO / "scenarios" / "vehicles"
ENVIRONMENTS = REPO / "scenarios" / "environments"
HEX, QUAD = "fiberthex.toml", "crazyflie21.toml"
DURATION = 40.0


@dataclass(frozen=True)
class Case:
    name: str
    vehicle: str
    environment: str
    flight: Flight
    effects: list[Effect] = field(default_factory=list)
    #: The effect keys the tool must name (exactly).
    expected: frozenset[str] = frozenset()


def _hex_flight(center: tuple[float, float, float], amplitude: tuple[float, float, float] = (0.4, 0.4, 0.35),
                period: tuple[float, float, float] = (9.0, 11.0, 4.0), seed: int = 3) -> Flight:
    return Flight(center, amplitude, period, seed=seed)


ROOM_H = _hex_flight((0.0, 0.0, 1.1), (0.4, 0.4, 0.5))
LOW_H = _hex_flight((0.0, 0.0, 0.55), (0.4, 0.4, 0.38))
HIGH_H = _hex_flight((0.0, 0.0, 1.75), (0.4, 0.4, 0.3))
WALL_H = _hex_flight((0.9, 0.0, 1.1), (0.4, 0.3, 0.35))
FAST_H = _hex_flight((0.0, 0.0, 1.2), (0.9, 0.9, 0.4), (5.0, 6.0, 4.0))
ROOM_Q = Flight((0.0, 0.0, 1.0), (0.25, 0.25, 0.3), (6.0, 7.0, 3.0))
LOW_Q = Flight((0.0, 0.0, 0.15), (0.2, 0.2, 0.11), (6.0, 7.0, 3.0))
HIGH_Q = Flight((0.0, 0.0, 2.05), (0.2, 0.2, 0.11), (6.0, 7.0, 3.0))
WALL_Q = Flight((1.35, 0.0, 1.0), (0.1, 0.2, 0.3), (6.0, 7.0, 3.0))
FAST_Q = Flight((0.0, 0.0, 1.0), (0.6, 0.6, 0.3), (4.0, 5.0, 3.0))

CASES: dict[str, Case] = {c.name: c for c in [
    Case("hex_ground_exp", HEX, "ceiling.toml", LOW_H,
         [Effect("ground", {"form": "exp", "amplitude": 0.25, "length": 0.12})], frozenset({"ground"})),
    Case("hex_ceiling_sat", HEX, "ceiling.toml", HIGH_H,
         [Effect("ceiling", {"form": "saturating", "amplitude": 0.15, "length": 0.25, "z": 2.2})],
         frozenset({"ceiling"})),
    Case("hex_wall", HEX, "wall.toml", WALL_H,
         [Effect("wall", {"point": (1.5, 0, 0), "normal": (-1, 0, 0), "pull": 0.06, "thrust_loss": 0.04,
                          "length": 0.2})], frozenset({"wall@wall1"})),
    Case("hex_rotor_loss", HEX, "ceiling.toml", ROOM_H, [Effect("rotor_loss", {"rotor": 3, "efficiency": 0.85})],
         frozenset({"rotor_loss[3]"})),
    Case("hex_com", HEX, "ceiling.toml", ROOM_H, [Effect("com_offset", {"offset": (0.015, -0.01, 0.0)})],
         frozenset({"com_offset"})),
    Case("hex_drag_wind", HEX, "ceiling.toml", FAST_H,
         [Effect("drag", {"coefficient": (0.5, 0.5, 0.3), "wind": (1.5, -1.0, 0.0)})], frozenset({"drag_wind"})),
    Case("hex_mass", HEX, "ceiling.toml", ROOM_H, [Effect("mass", {"mass": 2.55})], frozenset({"mass_error"})),
    Case("hex_clean_near", HEX, "wall.toml", _hex_flight((0.9, 0.0, 0.55), (0.4, 0.3, 0.38))),
    Case("hex_ceiling_rotor", HEX, "ceiling.toml", HIGH_H,
         [Effect("ceiling", {"form": "exp", "amplitude": 0.2, "length": 0.15, "z": 2.2}),
          Effect("rotor_loss", {"rotor": 5, "efficiency": 0.85})], frozenset({"ceiling", "rotor_loss[5]"})),
    Case("hex_ground_com", HEX, "ceiling.toml", LOW_H,
         [Effect("ground", {"form": "saturating", "amplitude": 0.12, "length": 0.2}),
          Effect("com_offset", {"offset": (0.012, 0.008, 0.0)})], frozenset({"ground", "com_offset"})),
    Case("quad_ground_inv", QUAD, "ceiling.toml", LOW_Q, [Effect("ground", {"form": "inverse_square",
                                                                            "amplitude": 1.5})], frozenset({"ground"})),
    Case("quad_ceiling_exp", QUAD, "ceiling.toml", HIGH_Q,
         [Effect("ceiling", {"form": "exp", "amplitude": 0.2, "length": 0.03, "z": 2.2})], frozenset({"ceiling"})),
    Case("quad_wall", QUAD, "wall.toml", WALL_Q,
         [Effect("wall", {"point": (1.5, 0, 0), "normal": (-1, 0, 0), "pull": 0.08, "length": 0.04})],
         frozenset({"wall@wall1"})),
    Case("quad_rotor_loss", QUAD, "ceiling.toml", ROOM_Q, [Effect("rotor_loss", {"rotor": 2, "efficiency": 0.85})],
         frozenset({"rotor_loss[2]"})),
    Case("quad_com", QUAD, "ceiling.toml", ROOM_Q, [Effect("com_offset", {"offset": (0.004, -0.003, 0.0)})],
         frozenset({"com_offset"})),
    Case("quad_drag_wind", QUAD, "ceiling.toml", FAST_Q,
         [Effect("drag", {"coefficient": (0.012, 0.012, 0.008), "wind": (1.0, -0.6, 0.0)})],
         frozenset({"drag_wind"})),
    Case("quad_mass", QUAD, "ceiling.toml", ROOM_Q, [Effect("mass", {"mass": 0.034})], frozenset({"mass_error"})),
    Case("quad_mass_wall", QUAD, "wall.toml", WALL_Q,
         [Effect("mass", {"mass": 0.034}),
          Effect("wall", {"point": (1.5, 0, 0), "normal": (-1, 0, 0), "pull": 0.08, "length": 0.04})],
         frozenset({"mass_error", "wall@wall1"})),
]}


def _digest() -> str:
    h = hashlib.sha256()
    for p in sorted(Path(__file__).parent.glob("*.py")):
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    path = REPO / "build" / "identify-logs" / _digest()
    path.mkdir(parents=True, exist_ok=True)
    return path


def cached_log(cases: dict[str, Case], name: str, prefix: str = "", duration: float = DURATION,
               names: list[str] | None = None) -> Path:
    """The log (Parquet) of ``cases[name]``, flying it — with every missing case of the same vehicle among
    ``names`` (default: all of ``cases``) — when not cached; ``prefix`` keeps case sets apart in the cache."""
    out = cache_dir()
    path = out / f"{prefix}{name}.parquet"
    if not path.exists():
        vehicle = cases[name].vehicle
        todo = [n for n in (names or list(cases)) if cases[n].vehicle == vehicle
                and not (out / f"{prefix}{n}.parquet").exists()]
        todo = todo if name in todo else [name, *todo]
        logs = simulate(VEHICLES / vehicle, [(cases[n].effects, cases[n].flight) for n in todo], duration)
        for n, df in zip(todo, logs):
            tmp = out / f".{prefix}{n}.tmp.parquet"
            df.to_parquet(tmp)
            tmp.replace(out / f"{prefix}{n}.parquet")
    return path


def log_path(name: str, names: list[str] | None = None) -> Path:
    """The case's log (Parquet), flying it — with every missing case of the same vehicle — when not cached."""
    return cached_log(CASES, name, names=names)


def load(name: str) -> pd.DataFrame:
    return pd.read_parquet(log_path(name))
