"""docs/foxglove/layout.json opens what a run publishes: every message path a panel plots names a channel the
views write (cosim/viewing/views.py) and a field that channel's schema has, for the demo's controllers and
vehicle; the 3D panel follows a frame the views publish."""

from __future__ import annotations

import json
import re
from typing import Any

from cosim.config.vehicle import load_vehicle
from cosim.log.columns import column
from cosim.scenario.loading import load_scenario
from cosim.viewing.views import plot_schemas
from tests.master_helpers import REPO

LAYOUT = REPO / "docs" / "foxglove" / "layout.json"
#: Channels that are not JSON plots (their schemas are Foxglove's well-known ones or cosim.Tick).
OTHER_TOPICS = {"/tf/body", "/tf/reference", "/scene", "/scene/rotor_forces", "/events", "/events/overrun_bursts",
                "/ticks"}
#: The 3D panel's own publish defaults (what a click in the panel would send), not data it reads.
PANEL_DEFAULTS = {"/clicked_point", "/initialpose", "/move_base_simple/goal"}


def _paths(node: Any) -> list[str]:
    if isinstance(node, dict):
        return [p for v in node.values() for p in _paths(v)]
    if isinstance(node, list):
        return [p for v in node for p in _paths(v)]
    return [node] if isinstance(node, str) and re.fullmatch(r"/[a-z_/]+(\.[A-Za-z0-9_.]+)?", node) else []


def _has_field(schema: dict[str, Any], parts: list[str]) -> bool:
    for part in parts:
        if part not in schema:
            return False
        schema = schema[part].get("properties", schema[part])
    return True


def test_every_plotted_path_is_a_published_field() -> None:
    scenario = load_scenario(REPO / "scenarios" / "demo.toml")
    vehicle = load_vehicle(REPO / "scenarios" / "vehicles" / "fiberthex.toml")
    schemas = plot_schemas([c.name for c in scenario.controllers], vehicle.n_rotors)
    layout = json.loads(LAYOUT.read_text())
    paths = [p for p in _paths(layout["configById"]) if p not in PANEL_DEFAULTS]
    assert len(paths) >= 15, paths
    for path in paths:
        topic, _, rest = path.partition(".")
        assert topic in schemas or topic in OTHER_TOPICS, path
        if topic in schemas:
            assert rest and _has_field(schemas[topic], rest.split(".")), path
        elif topic == "/ticks" and rest:
            assert column(rest).unit, path  # a ticks.parquet column with its unit
    follow = [v["followTf"] for k, v in layout["configById"].items() if k.startswith("3D")]
    assert follow == ["body"], follow
