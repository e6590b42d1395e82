"""The cases of `make beyond` (experiments/gp_beyond.py): what each collects, trains, flies and compares, and the
constants its figures are measured with (settling time, the issue's target, the bounding runs' names)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"
FEATURE_SETS_FILE = SCENARIOS / "gp" / "feature_sets.toml"  # sets beyond the built-in ones (e.g. "rotor")
SKIP_S = 2.0  # s of settling left out of every statistic (the DO-NMPC holds its estimate for 1 s)
TARGET_REDUCTION = 0.30  # the target: GP-NMPC RMS at least 30 % below the nominal NMPC's

@dataclass(frozen=True)
class Model:
    """A GP model file trained on a case's collection runs."""

    file: str  # under build/gp/
    feature_set: str = "position"
    # 200 points and 300 Adam steps: the hyperparameters fit on few (spaced) samples, so steps are cheap; at 150
    # they had not converged (edge pass GP-NMPC, 100 points: 5.72 mm at 150 steps, 5.60 at 300; 200 points: 5.46)
    inducing: int = 200
    iters: int = 300
    stride: int = 100  # control periods per residual window: 0.4 s, the velocity noise / (s h) well below the effects
    min_lengthscale: float = 0.1  # m: position lengthscales no shorter than about a rotor radius
    min_gain: float = 0.02  # held-out gain to use an output (cosim/gp/train.py MIN_GAIN: 5 % pruned learned ones)
    # s between the samples the hyperparameters are fitted on: non-overlapping windows, turbulence (OU, 1 Hz
    # corner: correlated over 0.16 s) nearly independent between them. On every window the marginal likelihood
    # took the turbulence met along each path for structure (edge pass: 5 cm lengthscales across the path).
    hyper_spacing: float = 0.4


@dataclass(frozen=True)
class Case:
    name: str
    part: str  # "a" | "b" | "c" | "d"
    collect: tuple[str, ...]  # collection scenarios (nominal NMPC)
    evaluate: str  # evaluation scenario, listing every controller flown
    models: tuple[Model, ...]
    controllers: tuple[str, ...]  # names in the evaluation scenario, each flown alone
    mode: str = "lockstep"
    duration: float | None = None  # s; None: the scenario's
    title: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


CASES: tuple[Case, ...] = (
    Case("small_room", "a", ("beyond_small_room_collect",), "beyond_small_room",
         (Model("beyond_small_room.safetensors"),), ("nmpc", "do_nmpc", "gp_nmpc", "gp_do_nmpc"),
         title="hover near wall1 and the ceiling of the small room"),
    Case("wall_hover", "a", ("beyond_wall_hover_collect",), "beyond_wall_hover",
         (Model("beyond_wall_hover.safetensors"),), ("nmpc", "do_nmpc", "gp_nmpc", "gp_do_nmpc"),
         title="hover 0.6 m from a wall, then 0.45 m"),
    Case("circle", "b", ("beyond_circle_collect",), "beyond_circle",
         (Model("beyond_circle.safetensors"),), ("nmpc", "do_nmpc", "gp_nmpc", "gp_do_nmpc"),
         title="slow circle past the four walls of the small room"),
    Case("wall_pass", "b", ("beyond_wall_pass_collect",), "beyond_wall_pass",
         (Model("beyond_wall_pass.safetensors"),), ("nmpc", "do_nmpc", "gp_nmpc", "gp_do_nmpc"),
         title="pass along a wall and back"),
    Case("edge_pass", "b", ("beyond_edge_pass_collect",), "beyond_edge_pass",
         (Model("beyond_edge_pass.safetensors"),), ("nmpc", "do_nmpc", "gp_nmpc", "gp_do_nmpc"),
         title="low passes across a platform edge: ground effect switching on and off"),
    # (c) is about a GP flown outside its data: the same recipe as (a), (b). Measured with 0.1 s windows, no
    # lengthscale floor and the same 0.4 s spacing: raw 2.78, blended 2.84 mm (the raw mean hardly extrapolates,
    # so blending buys little); with the 0.3 m floor and hyperparameters on every window the raw GP
    # extrapolated the wall's pull 0.7 m out (raw 7.87 mm, blended 5.43, nominal 3.74 mm 3-D RMS).
    Case("blend", "c", ("beyond_blend_collect",), "beyond_blend",
         (Model("beyond_blend.safetensors"),), ("nmpc", "gp_nmpc", "gp_blend"),
         title="GP with data near the wall only, flown 1.2 m out and back"),
    Case("full_rate", "d", ("beyond_small_room_collect",), "beyond_small_room",
         # 40 inducing points: with the one-step residual all six outputs pass (held-out gains 15-79 %), and six
         # outputs x 100 points x 15 features ran p50 2.25 ms, p99 3.26 ms, 618 overruns in 60 s (with 0.4 s
         # windows and the 0.3 m floor: p50 2.05 ms, 5 overruns). 6 x 40 kernel rows cost what 2 x 100 did.
         # "rotor" = extended without u: in this closed-loop data u is the controller's reaction to the
         # turbulence, and a GP on it flew worse than the nominal (lockstep 7.16 mm against 6.22; rotor 4.56).
         # Models and controllers pair up in order; the nominal NMPC is flown the same 60 s in realtime.
         (Model("beyond_small_room_extended.safetensors", feature_set="extended", inducing=40),
          Model("beyond_small_room_rotor.safetensors", feature_set="rotor", inducing=40)),
         ("nmpc", "gp_extended", "gp_rotor"),
         mode="realtime", duration=60.0, title="extended GP-NMPC, 60 s realtime at 250 Hz, small room"),
)


#: The run that bounds what a learned model of the state-dependent effects can reach (gp_beyond.run_case).
BOUND = "bound_perfect_model"
#: The same for the observer: the DO-NMPC where the deterministic effects are not there. What a GP + observer
#: with a perfect GP would still leave; if it is no lower than the DO-NMPC's, no model of the effects can help
#: the observer in that case.
BOUND_DO = "bound_observer"
