"""The FMU's own ``documentation/index.html``: how to fly it, its effects, and every variable with its unit.

Generated from the same variable list as the model descriptions, so the page cannot drift from the FMU.
"""

from __future__ import annotations

from html import escape

from cosim.config.fmu_parameters import DEFAULT_HOVER_POSITION, hover_commands
from cosim.fmu.variables import VARIABLES
from cosim.physics import registry


def _row(cells: list[str]) -> str:
    return "<tr>" + "".join(f"<td>{escape(c)}</td>" for c in cells) + "</tr>"


def index_html() -> str:
    forces = ", ".join(f"{f:.4f}" for f in hover_commands())
    effects = "".join(f"<li><code>{e.name}</code>: {escape(e.summary)}"
                      + (f" (switch <code>{e.enabled_name}</code>)" if e.fmu_enabled is not None else "") + "</li>"
                      for e in registry.plant_effects())
    rows = "\n".join(_row([v.name, v.causality, v.variability, v.type, v.unit or "-",
                           "" if v.start is None else str(v.start), v.description]) for v in VARIABLES)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>Multirotor FMU</title>
<style>body{{font-family:sans-serif;max-width:70em;margin:auto}}
td{{padding:0 .5em;border-bottom:1px solid #ddd}}</style>
</head><body>
<h1>Multirotor plant FMU</h1>
<p>A multirotor (up to 8 rotors, any layout, tilted rotors) near floors, ceilings and walls, generated from the
CasADi physics of <em>cosim</em>. Co-Simulation, FMI 2.0 and FMI 3.0 from the same C core. Units are SI.</p>
<h2>How to fly it</h2>
<ul>
<li>With no start values it is the Fiberthex hexarotor at rest at {DEFAULT_HOVER_POSITION} m (world, z up) over an
open floor at z = 0, every effect off, the rotor commands <code>f_cmd</code> at its hover forces [{forces}] N:
it hovers (drift below 1 mm in 5 s).</li>
<li>Each communication step, set <code>f_cmd[1..8]</code> (N, saturated to [force_min, force_max]; FMI 3: the
array <code>f_cmd</code>) and optionally the external wrench <code>ext.*</code>, call doStep (any step size; the
FMU integrates with RK4 steps of at most <code>solver_step_max</code>), read the outputs.</li>
<li><code>true_*</code> is the pose of the declared body origin (position m, quaternion body to world, velocity m/s,
body rates rad/s); <code>meas_*</code> the same with seeded sensor noise when <code>noise.enabled</code>;
<code>gammaI</code> the actual (lagged) rotor forces; <code>EFFECT.fx..tz</code> each effect's wrench (body frame,
about the declared origin).</li>
<li>Another vehicle or room: set the parameters (the SSP parameter sets shipped with cosim do it per vehicle);
<code>n_rotors</code> and <code>n_walls</code> say how many rotor and wall entries are used.</li>
<li>Turbulence and noise are seeded (<code>seed</code>): a run is reproducible.</li>
</ul>
<h2>Effects</h2><ul>{effects}</ul>
<h2>Variables</h2>
<table><tr><th>name</th><th>causality</th><th>variability</th><th>type</th><th>unit</th><th>start</th>
<th>description</th></tr>
{rows}
</table></body></html>
"""
