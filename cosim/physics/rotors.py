"""Rotor wrench map and first-order rotor lag (DESIGN.md §2).

Column i of the allocation matrix G is ``[a_i; r_i × a_i − s_i k_τ a_i]``: the force along the thrust axis
and its moment about the body origin, plus the reaction (drag) torque opposite to the spin.
"""

from __future__ import annotations

import casadi as ca

from cosim.physics.types import Expr


def allocation_column(position: Expr, axis: Expr, spin: Expr, torque_coefficient: Expr) -> Expr:
    """One column of G (6×1) for a rotor at ``position`` with unit ``axis`` and ``spin`` ±1."""
    return ca.vertcat(axis, ca.cross(position, axis) - spin * torque_coefficient * axis)


def thrust_column(position: Expr, axis: Expr) -> Expr:
    """Wrench of a unit force along ``axis`` applied at the hub, without reaction torque.

    Proximity effects change the inflow, hence the thrust at a given rotor speed, but not (to first order)
    the rotor's drag torque, so they act through this column rather than through G.
    """
    return ca.vertcat(axis, ca.cross(position, axis))


def point_force_wrench(position: Expr, force: Expr) -> Expr:
    """Wrench (about the body origin) of a body-frame ``force`` applied at ``position``."""
    return ca.vertcat(force, ca.cross(position, force))


def rotor_lag(gamma: Expr, command: Expr, force_min: Expr, force_max: Expr, time_constant: Expr) -> Expr:
    """γ̇ = (sat(γ_cmd) − γ) / τ: motors follow the saturated command with a first-order lag."""
    saturated = ca.fmin(ca.fmax(command, force_min), force_max)
    return (saturated - gamma) / time_constant
