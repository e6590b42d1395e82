"""Wall effect, per rotor and per wall plane.

A rotor near a vertical surface has its inflow blocked on one side: the wake is deflected and the low
pressure between rotor and wall pulls the vehicle toward the wall, while the rotor loses some thrust, which
tilts the vehicle (the thesis, ch. 3: the propeller nearest the wall is affected most). Measurements (e.g.
Conyers et al. 2018; McKinnon & Schoellig 2016 for wall and downwash interactions) show both decay within a
few radii. We model both with the same inverse-square decay as the ceiling law:

    s_ij = (R / d_ij)²,   d_ij = (hub_i − point_j)·n_j saturated at d_min_ratio · R
    F_ij = −attraction · T_i · s_ij · n_j            (world frame, applied at the hub)
    ΔT_i = −thrust_loss · T_i · Σ_j s_ij               (along the rotor axis)

The forces act at the hubs, so unequal rotor distances also produce a disturbing moment.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import casadi as ca

from cosim.physics.effects import Candidate, Effect, EffectContext, Param, RotorContext
from cosim.physics.rotors import point_force_wrench, thrust_column
from cosim.physics.smooth import smooth_max
from cosim.physics.types import Expr


def wall_decay(distance: Expr, radius: Expr, d_min_ratio: Expr) -> Expr:
    d_min = d_min_ratio * radius
    d = smooth_max(distance, d_min, 0.1 * d_min)
    return (radius / d) ** 2


def wall_wrench(
    ctx: RotorContext, walls: list[tuple[Expr, Expr, Expr]], attraction: Expr, thrust_loss: Expr,
    d_min_ratio: Expr, origin: Expr,
) -> Expr:
    """``walls``: (point, inward unit normal, active) per wall plane, world frame; ``origin``: body origin, world.

    Written per wall first (the normal in the body frame, the origin's distance), then per rotor, so the cost
    grows as rotors + walls rather than rotors × walls × (rotation + cross products).
    """
    normals_body = [ctx.rotation.T @ normal for _, normal, _ in walls]
    origin_distance = [ca.dot(origin - point, normal) for point, normal, _ in walls]
    wrench = ca.DM.zeros(6)
    for i in range(len(ctx.positions)):
        loss = ca.DM(0)
        pull = ca.DM.zeros(3)
        for (_, _, active), n_b, d0 in zip(walls, normals_body, origin_distance):
            s = active * wall_decay(d0 + ca.dot(ctx.positions[i], n_b), ctx.radius, d_min_ratio)
            loss += s
            pull += s * n_b
        force = -attraction * ctx.thrust[i] * pull
        wrench += ctx.active[i] * point_force_wrench(ctx.positions[i], force)
        wrench += ctx.active[i] * (-thrust_loss * ctx.thrust[i] * loss) * thrust_column(ctx.positions[i], ctx.axes[i])
    return wrench


def _term(ctx: EffectContext, v: Mapping[str, Any]) -> Any:
    return wall_wrench(ctx.rotors, ctx.surfaces.walls, v["attraction"], v["thrust_loss"], v["d_min_ratio"],
                       ctx.origin)


EFFECT = Effect(
    "wall", 30, "proximity", "wall effect: pull toward each wall plane and thrust loss of the rotors near it",
    params=(
        Param("attraction", 0.03, "1", "lateral pull toward the wall per unit thrust at d = R", 0.0, 1.0),
        Param("thrust_loss", 0.03, "1", "thrust loss of a rotor at d = R from a wall", 0.0, 0.5),
        Param("d_min_ratio", 1.0, "1", "saturation distance / R", 0.5, 10.0),
    ),
    term=_term, config="WallEffect",
    candidates=(Candidate("wall", ("attraction", "thrust_loss"), ("attraction", "thrust_loss"),
                          fixed=("d_min_ratio",), fixed_sources=("d_min_ratio",), per="wall",
                          signature="distance to {surface} [m]", linear=True, smooth=True, shape="pull_loss",
                          shared=True, hints=(("force_bias", "vary the distance to the wall"),)),),
    reference="thesis ch. 3; Conyers et al. 2018; McKinnon & Schoellig 2016",
)
