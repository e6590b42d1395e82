"""Environment and vehicle-fault effects, one module each: the physics and its declaration (:class:`Effect`).

Each effect returns a body-frame wrench ``[F; τ]`` about the declared body origin, so its contribution can be
reported separately (FMU diagnostics, identification ground truth) and summed by the plant. Parameters are
plain arguments, not the plant's parameter vector, so identification can make them free symbols and the
NMPC's prediction model can fix them at identified values. Every list of effects is derived from the
declarations by :mod:`cosim.physics.registry`, which also says how to add one.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from cosim.physics.types import Expr

Shape = Literal["scalar", "vec3", "rotor"]
#: When the plant evaluates the term: once per internal step and held over the RK4 stages ("proximity": the
#: costly geometric laws), at every stage ("live"), after the others from their total force ("total"), never
#: as a wrench ("sensor": measurement noise; "input": a wrench the co-simulation feeds in; "vehicle": a
#: correction of the vehicle's own parameters that only identification proposes).
Stage = Literal["proximity", "live", "total", "sensor", "input", "vehicle"]
AXES = ("x", "y", "z")


@dataclass(frozen=True)
class RotorContext:
    """Where the rotors are and what they push, evaluated once per model evaluation and shared by effects."""

    rotation: Expr  # body -> world
    positions: list[Expr]  # hub positions, body frame, about the declared origin
    axes: list[Expr]  # unit thrust axes, body frame
    hubs_world: list[Expr]  # hub positions, world frame
    active: list[Expr]  # 1 for a rotor that exists, else 0
    thrust: list[Expr]  # force each rotor makes out of proximity (after efficiency), N
    radius: Expr  # rotor radius R, m


@dataclass(frozen=True)
class Surfaces:
    """The environment's planes as expressions: floor height and extent, ceiling height, walls."""

    floor_z: Expr
    floor_extent: tuple[Expr, Expr, Expr, Expr]  # x_min, x_max, y_min, y_max
    ceiling_z: Expr
    walls: list[tuple[Expr, Expr, Expr]]  # (point, inward unit normal, active), world frame


@dataclass
class EffectContext:
    """Everything an effect term may read, filled by whoever assembles a model (plant, NMPC, identification).

    ``columns`` are the rotors' allocation columns G_i (with reaction torque), ``gamma`` the rotor forces
    before any efficiency; ``force`` (total stage only) the body force of every other term.
    """

    rotors: RotorContext
    surfaces: Surfaces
    origin: Expr  # declared body origin, world
    origin_velocity: Expr  # its velocity, world
    columns: list[Expr]
    gamma: list[Expr]
    turbulence_state: Expr = None
    turbulence_weight: Expr = None
    external: Expr = None
    force: Expr = None


@dataclass(frozen=True)
class Param:
    """One parameter of an effect: its key in the scenario's section, default, unit and physical range.

    ``fmu`` names the FMU variable (``{effect}``, ``{key}``, ``{c}`` for a vec3 component, ``{i}`` the 1-based
    rotor); empty: ``{effect}.{key}`` (+ ``.{c}``), or ``rotor[{i}].{key}`` for a per-rotor value.
    """

    key: str
    default: float | tuple[float, float, float]
    unit: str = "1"
    description: str = ""
    min: float | None = None
    max: float | None = None
    shape: Shape = "scalar"
    fmu: str = ""

    def fmu_name(self, effect: str, c: str = "", i: int = 0) -> str:
        pattern = self.fmu or {"scalar": "{effect}.{key}", "vec3": "{effect}.{key}.{c}",
                               "rotor": "rotor[{i}].{key}"}[self.shape]
        return pattern.format(effect=effect, key=self.key, c=c, i=i)

    def component_default(self, k: int = 0) -> float:
        return float(self.default[k]) if isinstance(self.default, tuple) else float(self.default)


Per = Literal["vehicle", "rotor", "floor", "ceiling", "wall"]


@dataclass(frozen=True)
class Scale:
    """The declared vehicle's size: what a physical range of an identified parameter is relative to."""

    mass: float  # kg
    weight: float  # N
    arm: float  # largest hub distance from the body origin, m
    inertia: tuple[float, float, float]  # diagonal, kg m²


@dataclass(frozen=True)
class Site:
    """One instance of a candidate that identification fits: the vehicle's numbers, which rotor (0-based, per-rotor
    candidates) and the values of the candidate's ``fixed`` parameters (by their names in the result)."""

    mass: float
    inertia: Any  # 3x3 array
    columns: list[Any]  # allocation columns G_i (with reaction torque), DM
    rotor: int | None = None
    fixed: Mapping[str, float] = field(default_factory=dict)


#: (ctx, signals, site, θ) -> body wrench the candidate adds. ``signals`` has the per-sample symbols p, R, v, w,
#: gamma (list), sf (specific force, body), wdot; ``ctx`` is the effect context built from them.
FitTerm = Callable[[EffectContext, Any, Site, Any], Expr]
#: (samples, site) -> the signal the effect grows with, one value per sample (numpy; same attribute names).
Trace = Callable[[Any, Site], Any]
#: Physical range of each fitted parameter (absent: none beyond the fitting bounds).
Ranges = Callable[[Scale], Mapping[str, tuple[float, float]]]
#: Fitting bounds of a vehicle correction from the declared values (one per parameter).
Bounds = Callable[[Sequence[float]], list[tuple[float, float]]]


@dataclass(frozen=True)
class Candidate:
    """How identification looks for the effect: which parameters it fits, which it holds, what it scales with,
    and where a fit goes (the scenario section, the vehicle, a bias). Everything identification and the closed
    loop know about one effect is here; their code loops over :func:`cosim.physics.registry.candidates`.

    ``params`` are the names in the identification result; ``sources`` the matching ``Param`` keys (``key`` or
    ``key.c``) that give each one's default and bounds (empty for a vehicle correction, whose bounds come from
    the vehicle via ``bounds``). ``fixed`` are held, not fitted (``fixed_sources`` their Param keys): at the
    declared value if the environment file gives one, else the default; with ``fixed_declared`` False always at
    the default (a component the flight cannot show). ``per``: one candidate per vehicle, per rotor, or about a
    surface (floor, the ceiling, each wall). ``signature`` labels the signal the effect grows with (the evidence
    plot's x axis; ``{rotor}``, ``{surface}`` name the instance), ``trace`` computes it (None: the distance to the
    candidate's surface, or time).

    ``fit``: the term with free parameters (None: the effect's own ``term`` at :func:`registry.candidate_values`).
    ``smooth``: the term reads the fast, jittery rotor forces γ, so identification smooths it like the residual's
    model side. ``shape``: the proximity law also has a shape-free form (:mod:`cosim.identify.shapes`): a thrust
    gain, or a pull plus a thrust loss. ``bias``: a constant body force or torque (the search offers biases only
    when no physical effect explains as much). ``vehicle_field``: a correction of that vehicle field rather than
    a wrench (``bounds`` its fitting bounds). ``physical``: the range a real vehicle can have ("params": the
    source Params' ranges). ``hints``: (other candidate, the excitation that tells the two apart). ``shared``: the
    plant has one parameter set for all surfaces of the kind (the first model-file entry is used). ``order``:
    place in identification's list (None: the effect's order; the search breaks ties by it). ``via``: the
    plant effect that carries a bias in a model file (per-rotor force offsets, least squares through G).
    ``grid``: parameters the term is nonlinear in, whose fit starts from the best point of a grid over their
    physical range (the others must enter linearly: solved by least squares at each point). ``drift``: the term
    changes with the time since the log's start, so it stands only where the residual changes steadily.
    """

    name: str
    params: tuple[str, ...]
    sources: tuple[str, ...] = ()
    fixed: tuple[str, ...] = ()
    fixed_sources: tuple[str, ...] = ()
    fixed_declared: bool = True
    per: Per = "vehicle"
    signature: str = "t [s]"
    linear: bool = False
    fit: FitTerm | None = None
    trace: Trace | None = None
    smooth: bool = False
    shape: Literal["thrust", "pull_loss"] | None = None
    bias: Literal["force", "torque"] | None = None
    vehicle_field: str = ""
    bounds: Bounds | None = None
    physical: Ranges | Literal["params"] | None = None
    hints: tuple[tuple[str, str], ...] = ()
    shared: bool = False
    order: int | None = None
    via: str = ""
    grid: tuple[str, ...] = ()
    drift: bool = False

    @property
    def surface_kind(self) -> bool:
        """About a surface of the environment (floor, ceiling, a wall) rather than the vehicle or a rotor."""
        return self.per not in ("vehicle", "rotor")

    @property
    def several(self) -> bool:
        """Several instances of the kind may exist (rotors, walls): a result's key names which."""
        return self.per in ("rotor", "wall")

    def surface_label(self, j: int = 1) -> str | None:
        """The environment's label of the ``j``-th surface this candidate is about (``Environment.surfaces``)."""
        if not self.surface_kind:
            return None
        return f"{self.per}{j}" if self.several else self.per

    def names(self) -> dict[str, str]:
        """Param source (``key`` or ``key.c``) -> name in the result, fitted and fixed parameters."""
        return dict(zip(self.sources + self.fixed_sources, self.params + self.fixed))


Term = Callable[[EffectContext, Mapping[str, Any]], Expr]
#: (γ_i, the effect's values, rotor i (0-based), its switch or None when always on) -> the force rotor i makes.
ThrustModifier = Callable[[Expr, Mapping[str, Any], int, Expr], Expr]
#: (the effect's values) -> the true centre of mass in the declared body frame.
CentreOfMass = Callable[[Mapping[str, Any]], Expr]


@dataclass(frozen=True)
class Effect:
    """One effect, declared once. ``term(ctx, values)`` is its wrench, ``values`` mapping each ``Param.key`` to
    an expression (a 3-vector for vec3, a list per rotor for rotor-shaped parameters).

    ``config`` names its scenario section class (empty: no section); ``fmu_enabled`` the FMU's default of its
    ``{name}.enabled`` switch (None: no switch); ``deterministic`` whether a prediction model may include it.
    A modifier says what else it changes, so every model assembles it alike (:mod:`cosim.physics.vehicle_model`):
    ``thrust`` the force each rotor makes (every other term sees it), ``centre_of_mass`` the point the body turns
    about (the models' states stay those of the declared origin).
    """

    name: str
    order: int
    stage: Stage
    summary: str
    params: tuple[Param, ...] = ()
    term: Term | None = None
    config: str = ""
    fmu_enabled: float | None = 0.0
    deterministic: bool = True
    candidates: tuple[Candidate, ...] = ()
    reference: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    thrust: ThrustModifier | None = None
    centre_of_mass: CentreOfMass | None = None

    def param(self, key: str) -> Param:
        for p in self.params:
            if p.key == key:
                return p
        raise KeyError(f"effect {self.name!r} has no parameter {key!r}")

    @property
    def enabled_name(self) -> str:
        return f"{self.name}.enabled"

    @property
    def wrench(self) -> bool:
        """Whether the plant reports this effect's wrench as an output."""
        return self.stage in ("proximity", "live", "total", "input")


def values_from(effect: Effect, lookup: Callable[[str], Expr], n_rotors: int,
                vec3: Callable[[list[Expr]], Expr]) -> dict[str, Any]:
    """The ``values`` argument of a term from a lookup by FMU name (the plant's parameter vector)."""
    out: dict[str, Any] = {}
    for p in effect.params:
        if p.shape == "scalar":
            out[p.key] = lookup(p.fmu_name(effect.name))
        elif p.shape == "vec3":
            out[p.key] = vec3([lookup(p.fmu_name(effect.name, c=c)) for c in AXES])
        else:
            out[p.key] = [lookup(p.fmu_name(effect.name, i=i + 1)) for i in range(n_rotors)]
    return out
