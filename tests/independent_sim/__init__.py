"""An independent multirotor flight simulator for identify's tests (nothing from cosim.physics or the FMU).

Written from the physics: a rigid body about its *true* centre of mass, integrated with classical RK4 at 200 Hz in
numpy; first-order rotor lag; a cascaded PD position/attitude controller of its own at the log rate; effects in
functional forms of its own (per-rotor exponential / saturating / inverse-square proximity gains evaluated at
each hub, a per-hub pull towards a wall, a weak rotor, a shifted centre of mass, rotor drag in wind, a wrong mass).
Vehicle geometry is read from the TOML file directly (``tomllib``), not through cosim.config.

Each log row holds the DESIGN.md §3 columns (``t px py pz qw qx qy qz vx vy vz wx wy wz f1..fn``, the logged
pose is the *declared* body origin's) and ``truth_fx … truth_tz``: the noise-free residual of the declared model,
``m_decl Rᵀ(a + g e_z) − G_F γ`` and ``J_decl ω̇ + ω × J_decl ω − G_τ γ`` from the exact accelerations.
"""

from tests.independent_sim.sim import Effect, Flight, simulate

__all__ = ["Effect", "Flight", "simulate"]
