"""The FMU's unit definitions: every unit a variable uses, as SI base-unit exponents (FMI ``<BaseUnit>``).

One table for both model descriptions (FMI 2.0 and 3.0 declare units the same way); a variable whose unit is
missing here fails the build, so no variable ships without a declared unit.
"""

from __future__ import annotations

# unit -> {base unit: exponent}; FMI base units are kg, m, s, A, K, mol, cd, rad.
SI_BASE: dict[str, dict[str, int]] = {
    "1": {},
    "m": {"m": 1},
    "s": {"s": 1},
    "kg": {"kg": 1},
    "rad": {"rad": 1},
    "Hz": {"s": -1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad/s": {"rad": 1, "s": -1},
    "kg.m2": {"kg": 1, "m": 2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
}


def unit_definitions_xml(units: set[str], indent: str = "  ") -> list[str]:
    """``<UnitDefinitions>`` lines for ``units`` (each must be in :data:`SI_BASE`)."""
    unknown = sorted(units - SI_BASE.keys())
    if unknown:
        raise ValueError(f"units without a definition in cosim/fmu/units.py: {unknown}")
    lines = [f"{indent}<UnitDefinitions>"]
    for name in sorted(units):
        exps = " ".join(f'{base}="{e}"' for base, e in SI_BASE[name].items())
        lines.append(f'{indent}  <Unit name="{name}"><BaseUnit{" " + exps if exps else ""}/></Unit>')
    return [*lines, f"{indent}</UnitDefinitions>"]
