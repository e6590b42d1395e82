"""The 3D scene of a run as Foxglove primitives: the room from the environment, the vehicle from the vehicle file.

Everything is built from the resolved scenario stored in the run's manifest (``vehicle_model``,
``environment_model``), so a recording needs nothing but the run directory. Frames: ``world`` (ENU, z up, the
floor at its declared z) and ``body`` (FLU at the centre of mass), as docs/conventions.md defines them. Walls and
floors are planes in the environment file; they are drawn as thin slabs 6 m wide (or the floor's declared
extent), centred where the reference sits, which is what a viewer needs to judge the distance.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CubePrimitive,
    CylinderPrimitive,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    Timestamp,
    Vector3,
)

#: Length of a rotor's force arrow per newton of force (m/N): 12 N, the Fiberthex's limit, is 0.6 m.
ARROW_M_PER_N = 0.05
SLAB_M = 6.0  # side of a drawn wall / floor / ceiling when the file gives no extent
THICK_M = 0.02
_ROOM = Color(r=0.6, g=0.65, b=0.7, a=0.35)
_ARM = Color(r=0.2, g=0.2, b=0.2, a=1.0)
_ROTOR = Color(r=0.1, g=0.4, b=0.9, a=0.6)
_FORCE = Color(r=0.95, g=0.3, b=0.1, a=0.9)


def _quat_from_to(a: Sequence[float], b: Sequence[float]) -> Quaternion:
    """The shortest rotation taking unit vector ``a`` onto unit vector ``b``."""
    ax, ay, az = a
    bx, by, bz = b
    dot = ax * bx + ay * by + az * bz
    cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    if dot < -0.999999:  # opposite: half a turn about any axis normal to a
        nx, ny, nz = (0.0, 0.0, 1.0) if abs(az) < 0.9 else (1.0, 0.0, 0.0)
        cx, cy, cz = ay * nz - az * ny, az * nx - ax * nz, ax * ny - ay * nx
        n = math.sqrt(cx * cx + cy * cy + cz * cz)
        return Quaternion(x=cx / n, y=cy / n, z=cz / n, w=0.0)
    w = 1.0 + dot
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return Quaternion(x=cx / n, y=cy / n, z=cz / n, w=w / n)


def _unit(v: Sequence[float]) -> tuple[float, float, float]:
    n = math.sqrt(sum(x * x for x in v)) or 1.0
    return (v[0] / n, v[1] / n, v[2] / n)


def _slab(centre: Sequence[float], normal: Sequence[float], width: float, height: float) -> CubePrimitive:
    """A thin box centred at ``centre`` whose thin side (its local z) is along ``normal``."""
    pose = Pose(position=Vector3(x=centre[0], y=centre[1], z=centre[2]),
                orientation=_quat_from_to((0.0, 0.0, 1.0), _unit(normal)))
    return CubePrimitive(pose=pose, size=Vector3(x=width, y=height, z=THICK_M), color=_ROOM)


def _extent(value: Any, around: float) -> tuple[float, float]:
    """(centre, size) along one axis: the declared extent, else SLAB_M around the reference."""
    if isinstance(value, (list, tuple)) and len(value) == 2:
        return (value[0] + value[1]) / 2, abs(value[1] - value[0])
    return around, SLAB_M


def room_cubes(environment: dict[str, Any], centre: Sequence[float]) -> list[CubePrimitive]:
    """Floor, ceiling and walls of an ``environment_model`` (as the manifest stores it), around ``centre``."""
    floor = environment.get("floor") or {"z": 0.0}
    z0 = float(floor.get("z", 0.0))
    ceiling = environment.get("ceiling")
    z1 = float(ceiling["z"]) if ceiling else z0 + 3.0
    (cx, sx), (cy, sy) = _extent(floor.get("x"), centre[0]), _extent(floor.get("y"), centre[1])
    cubes = [_slab((cx, cy, z0 - THICK_M / 2), (0.0, 0.0, 1.0), sx, sy)]
    if ceiling:
        cubes.append(_slab((cx, cy, z1 + THICK_M / 2), (0.0, 0.0, 1.0), sx, sy))
    for wall in environment.get("walls") or []:
        n = _unit(wall["normal"])
        p = wall["point"]
        d = sum((centre[i] - p[i]) * n[i] for i in range(3))  # the reference's distance from the wall
        foot = [centre[i] - d * n[i] for i in range(3)]
        foot[2] = (z0 + z1) / 2
        cubes.append(_slab(foot, n, z1 - z0, SLAB_M))
    return cubes


def vehicle_parts(vehicle: dict[str, Any]) -> tuple[LinePrimitive, list[CylinderPrimitive]]:
    """The arms (lines from the centre of mass to each hub) and the rotor discs, in the body frame."""
    rotors = vehicle.get("rotors") or []
    radius = float(vehicle.get("rotor_radius", 0.1))
    points: list[Point3] = []
    discs = []
    for r in rotors:
        x, y, z = r["position"]
        points += [Point3(x=0.0, y=0.0, z=0.0), Point3(x=x, y=y, z=z)]
        pose = Pose(position=Vector3(x=x, y=y, z=z), orientation=_quat_from_to((0.0, 0.0, 1.0), _unit(r["axis"])))
        discs.append(CylinderPrimitive(pose=pose, size=Vector3(x=2 * radius, y=2 * radius, z=0.01),
                                       bottom_scale=1.0, top_scale=1.0, color=_ROTOR))
    arms = LinePrimitive(type=LinePrimitiveLineType.LineList, thickness=0.015, points=points, color=_ARM)
    return arms, discs


class Scene:
    """The SceneUpdates of one run: the static room and vehicle, and the rotor-force arrows of a tick."""

    def __init__(self, scenario: dict[str, Any]) -> None:
        vehicle = scenario.get("vehicle_model") or {}
        centre = (scenario.get("reference") or {}).get("position") or [0.0, 0.0, 1.0]
        self.room = room_cubes(scenario.get("environment_model") or {}, centre)
        self.arms, self.discs = vehicle_parts(vehicle)
        rotors = vehicle.get("rotors") or []
        self.hubs = [Vector3(x=r["position"][0], y=r["position"][1], z=r["position"][2]) for r in rotors]
        self.arrow_turns = [_quat_from_to((1.0, 0.0, 0.0), _unit(r["axis"])) for r in rotors]

    def static(self, stamp: Timestamp) -> SceneUpdate:
        """Room (world frame) and vehicle frame (body frame, locked to it so it moves with the pose)."""
        room = SceneEntity(timestamp=stamp, frame_id="world", id="room", cubes=self.room)
        body = SceneEntity(timestamp=stamp, frame_id="body", id="vehicle", frame_locked=True, lines=[self.arms],
                           cylinders=self.discs)
        return SceneUpdate(entities=[room, body])

    def forces(self, stamp: Timestamp, forces: Sequence[float]) -> SceneUpdate:
        """One arrow per rotor along its thrust axis, ARROW_M_PER_N long per newton (body frame)."""
        arrows = []
        for hub, turn, f in zip(self.hubs, self.arrow_turns, forces):
            length = max(0.0, float(f)) * ARROW_M_PER_N if math.isfinite(f) else 0.0
            arrows.append(ArrowPrimitive(pose=Pose(position=hub, orientation=turn), shaft_length=length,
                                         shaft_diameter=0.01, head_length=0.03, head_diameter=0.03, color=_FORCE))
        entity = SceneEntity(timestamp=stamp, frame_id="body", id="rotor_forces", frame_locked=True, arrows=arrows)
        return SceneUpdate(entities=[entity])
