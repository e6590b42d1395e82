"""Rotor wrench map and first-order rotor lag (DESIGN.md §2).

Column i of the allocation matrix G is ``[a_i; r_i × a_i − s_i k_τ a_i]``: the force along the thrust axis
and its moment about the body origin, plus the reaction (drag) torque opposite to the spin.
"""

from __future__ import annotations

import casadi as ca


def allocation_column(position: ca.SX, axis: ca.SX, spin: ca.SX, torque_coefficient: ca.SX) -> ca.SX:
    """One column of G (6×1) for a rotor at ``position`` with unit ``axis`` and ``spin`` ±1."""
    return ca.vertcat(axis, ca.cross(position, axis) - spin * torque_coefficient * axis)


def thrust_column(position: ca.SX, axis: ca.SX) -> ca.SX:
    """Wrench of a unit force along ``axis`` applied at the hub, without reaction torque.

    Proximity effects change the inflow, hence the thrust at a given rotor speed, but not (to first order)
    the rotor's drag torque, so they act through this column rather than through G.
    """
    return ca.vertcat(axis, ca.cross(position, axis))


def point_force_wrench(position: ca.SX, force: ca.SX) -> ca.SX:
    """Wrench (about the body origin) of a body-frame ``force`` applied at ``position``."""
    return ca.vertcat(force, ca.cross(position, force))


def rotor_lag(gamma: ca.SX, command: ca.SX, force_min: ca.SX, force_max: ca.SX, time_constant: ca.SX) -> ca.SX:
    """γ̇ = (sat(γ_cmd) − γ) / τ: motors follow the saturated command with a first-order lag."""
    saturated = ca.fmin(ca.fmax(command, force_min), force_max)
    return (saturated - gamma) / time_constant
