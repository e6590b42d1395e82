"""Helpers for master tests: scenarios built from dicts, runs in a temporary directory, reading results back."""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Any

import pandas as pd

from cosim.master.loop import Master, RunOptions
from cosim.master.recorder import load_ticks
from cosim.scenario.loading import scenario_from_dict
from cosim.scenario.schema import Scenario

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"
#: Columns that depend on the wall clock (solve and arrival times), excluded from determinism checks.
WALL_CLOCK = ("solve_ms", "latency_ms", "wall_lag_ms", "master_us", "overrun")


def scenario(controllers: list[dict[str, Any]] | None = None, **overrides: Any) -> Scenario:
    data: dict[str, Any] = {
        "name": "test", "duration": 2.0, "seed": 3,
        "vehicle": "vehicles/fiberthex.toml", "environment": "environments/small_room.toml",
        "effects": {"ground": {"enabled": True}, "turbulence": {"enabled": True}, "noise": {"enabled": True}},
        "reference": {"kind": "hover", "position": [0.0, 0.0, 1.0]},
        "controllers": controllers or [{"name": "pid", "module": "controllers.geometric", "active": True}],
    }
    data.update(overrides)
    return scenario_from_dict(data, base_dir=SCENARIOS)


def run(sc: Scenario, tmp: Path, **options: Any) -> tuple[dict[str, Any], Path]:
    master = Master(sc, RunOptions(runs_dir=tmp, **options))
    manifest = master.run()
    return manifest, master.run_dir


def run_in_thread(sc: Scenario, tmp: Path, **options: Any) -> tuple[Master, threading.Thread, dict[str, Any]]:
    master = Master(sc, RunOptions(runs_dir=tmp, **options))
    result: dict[str, Any] = {}

    def target() -> None:
        try:
            result["manifest"] = master.run()
        except Exception as exc:  # surfaced by the test
            result["error"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    return master, thread, result


def ticks(run_dir: Path) -> pd.DataFrame:
    return load_ticks(run_dir)


def events(run_dir: Path, kind: str | None = None) -> list[dict[str, Any]]:
    rows = [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]
    return [r for r in rows if kind is None or r["event"] == kind]


def deterministic_columns(df: pd.DataFrame) -> pd.DataFrame:
    return df[[c for c in df.columns if not any(c == w or c.endswith("__" + w) for w in WALL_CLOCK)]]
