"""The FMU's model, the NMPC's prediction and identify's prediction are one vehicle model: equal derivatives.

For each deterministic effect of the registry alone and every pair, the three assemblies get the same vehicle
(fiberthex), room (small_room: floor, four walls, a ceiling, so every proximity term is non-zero) and effect
parameters, and their continuous-time derivatives are compared on 1 000 seeded random states and inputs inside
the validity region, mapped onto one layout [p, q, v, ω, γ] of the declared body origin. The FMU side is the
CasADi expression its C is generated from (:mod:`cosim.physics.plant`; the compiled FMU is tied to it by
tests/test_fmu_agrees_with_casadi.py). Turbulence and sensor noise are left out: they are stochastic (a seeded
sample, not a function of state and input) and no prediction model carries them; the external wrench is an
input of the co-simulation, not a model effect.
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pytest

from cosim.config.effects import Effects
from cosim.config.environment import DeclaredEffect, Environment, load_environment
from cosim.config.fmu_parameters import plant_parameters
from cosim.config.vehicle import Vehicle, default_vehicle_path, load_vehicle
from cosim.identify.predict import model_dynamics
from cosim.physics import plant, registry, rigid_body
from cosim.physics.params import MAX_ROTORS, MAX_WALLS, PARAM_INDEX, ParamView, default_vector
from cosim.physics.prediction import PredictionModel
from tests.conftest import ENVIRONMENTS, REPO

N_SAMPLES = 1000
TOLERANCE = 1e-12  # absolute plus relative to the FMU's derivative

#: Non-default parameters, so an effect that a model drops or mis-assembles shows.
SETTINGS: dict[str, dict[str, Any]] = {
    "ground": {"body_coefficient": 2.3},
    "ceiling": {"gain": 0.16},
    "wall": {"attraction": 0.05, "thrust_loss": 0.04},
    "drag": {"coefficient": (0.35, 0.25, 0.12), "wind": (0.6, -0.4, 0.0)},
    "rotor_loss": {"efficiency": [1.0, 0.85, 1.0, 1.0, 0.9, 1.0]},
    "force_offset": {"offsets": [0.0, 0.0, 2.6, 0.0, 0.0, 1.3]},
    "com_offset": {"offset": (0.012, -0.008, 0.015)},
}
EFFECTS = [e.name for e in registry.deterministic()]
COMBINATIONS = [(e,) for e in EFFECTS] + list(itertools.combinations(EFFECTS, 2))
def _sections(names: tuple[str, ...]) -> Effects:
    update = {n: Effects().section(n).model_copy(update={"enabled": True, **SETTINGS[n]}) for n in names}
    return Effects().model_copy(update=update)


def _declared(names: tuple[str, ...], vehicle: Vehicle, env: Environment) -> Environment:
    """The effects as an environment file declares them (identify's input), one entry per surface of a kind."""
    sections = _sections(names)
    out = []
    for name in names:
        e = registry.effect(name)
        for c in e.candidates:
            surfaces = [s.label for s in env.surfaces() if s.label.startswith(c.per)] if c.surface_kind else [None]
            for label in surfaces:
                out += [DeclaredEffect(name=c.name, rotor=rotor, surface=label, params=params)
                        for rotor, params in registry.section_entries(e, c, sections.section(name).model_dump(),
                                                                      vehicle.n_rotors)]
    return env.model_copy(update={"effects": out})


def _plant_vector(vehicle: Vehicle, env: Environment, names: tuple[str, ...]) -> ca.DM:
    values = plant_parameters(vehicle, env, _sections(names))
    P = default_vector()
    for name, value in values.items():
        if name in PARAM_INDEX:
            P[PARAM_INDEX[name]] = float(value)
    for i in range(MAX_ROTORS):
        P[PARAM_INDEX[f"rotor[{i + 1}].active"]] = float(i < vehicle.n_rotors)
    for j in range(MAX_WALLS):
        P[PARAM_INDEX[f"wall[{j + 1}].active"]] = float(j < len(env.walls))
    return ca.DM(P)


def _common(n: int) -> tuple[ca.SX, ca.SX, Any]:
    """Symbols of the common layout: x = [p, q, v, ω, γ] of the declared origin, the rotor commands."""
    x, f = ca.SX.sym("x", 13 + n), ca.SX.sym("f", n)
    return x, f, (x[0:3], x[3:7], x[7:10], x[10:13], x[13:])


def _fmu_side(vehicle: Vehicle) -> ca.Function:
    """ẋ of the plant (proximity terms at x, no turbulence) in the common layout, P an input."""
    n = vehicle.n_rotors
    x, f, (p, q, v, w, gamma) = _common(n)
    Pv = ca.SX.sym("P", len(default_vector()))
    P = ParamView(Pv)
    R = rigid_body.quat_to_rotation(q)
    c = plant.model(P).centre_of_mass()
    pad = ca.SX.zeros(MAX_ROTORS - n)
    xs = ca.vertcat(p + R @ c, q, v + R @ ca.cross(w, c), w, gamma, pad, ca.SX.zeros(plant.NX - 13 - MAX_ROTORS))
    u = ca.vertcat(f, pad, ca.SX.zeros(plant.N_EXTERNAL))
    wrenches, weight = plant.proximity_terms(plant.StateView(xs), P)
    held = sum(wrenches.values(), ca.SX.zeros(6))
    xd = plant.continuous_dynamics(xs, u, ca.SX.zeros(plant.NW), ca.SX(1.0), P, held, weight)
    w_dot = xd[10:13]
    v_dot = xd[7:10] - R @ ca.cross(w_dot, c) - R @ ca.cross(w, ca.cross(w, c))  # origin = CoM − R c
    return ca.Function("fmu_side", [x, f, Pv], [ca.vertcat(v, xd[3:7], v_dot, w_dot, xd[13:13 + n])])


def _quaternion(eta: ca.SX) -> ca.SX:
    """Unit quaternion of ZYX Euler angles (roll, pitch, yaw)."""
    cr, sr = ca.cos(eta[0] / 2), ca.sin(eta[0] / 2)
    cp, sp = ca.cos(eta[1] / 2), ca.sin(eta[1] / 2)
    cy, sy = ca.cos(eta[2] / 2), ca.sin(eta[2] / 2)
    return ca.vertcat(cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                      cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def _euler(q: ca.SX) -> ca.SX:
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ca.vertcat(ca.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)), ca.asin(2 * (w * y - z * x)),
                      ca.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def _nmpc_side(vehicle: Vehicle, env: Environment, names: tuple[str, ...]) -> ca.Function:
    """The NMPC's ẋ (input γ̇ = the motor lag's, which the NMPC leaves to its input) in the common layout."""
    n = vehicle.n_rotors
    x, f, (p, q, v, w, gamma) = _common(n)
    sections = _sections(names)
    values = {k: sections.section(k).model_dump(exclude={"enabled"}) for k in names}
    model = PredictionModel(vehicle).with_effects(values, env).continuous()
    lo, hi = vehicle.force_limits
    gamma_dot = (ca.fmin(ca.fmax(f, lo), hi) - gamma) / vehicle.rotor_time_constant
    eta = _euler(q)
    xd = model(ca.vertcat(p, eta, v, w, gamma), gamma_dot, ca.SX.zeros(n))
    eta_s = ca.SX.sym("eta", 3)
    q_dot = ca.substitute(ca.jacobian(_quaternion(eta_s), eta_s), eta_s, eta) @ xd[3:6]
    return ca.Function("nmpc_side", [x, f], [ca.vertcat(xd[0:3], q_dot, xd[6:])])


def _identify_side(vehicle: Vehicle, env: Environment, names: tuple[str, ...]) -> ca.Function:
    n = vehicle.n_rotors
    x, f, _ = _common(n)
    dynamics, values = model_dynamics(vehicle, _declared(names, vehicle, env))
    return ca.Function("identify_side", [x, f], [dynamics(x, f, values)])


def _samples(vehicle: Vehicle, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """States in the room (hubs clear of the walls), |tilt| < 55°, rotor forces and commands within limits."""
    n, m = vehicle.n_rotors, N_SAMPLES
    lo, hi = vehicle.force_limits
    roll, pitch = rng.uniform(-0.7, 0.7, (2, m))
    yaw = rng.uniform(-np.pi, np.pi, m)
    eta = ca.SX.sym("eta", 3)
    q = np.asarray(ca.Function("q", [eta], [_quaternion(eta)]).map(m)(np.vstack([roll, pitch, yaw])))
    p = np.vstack([rng.uniform(-0.4, 0.4, (2, m)), rng.uniform(0.15, 2.0, (1, m))])
    x = np.vstack([p, q, rng.uniform(-2.0, 2.0, (3, m)), rng.uniform(-3.0, 3.0, (3, m)),
                   rng.uniform(lo, hi, (n, m))])
    return x, rng.uniform(lo, hi, (n, m))


Setup = tuple[Vehicle, Environment, ca.Function, np.ndarray, np.ndarray]


def make_setup() -> Setup:
    vehicle = load_vehicle(default_vehicle_path())
    env = load_environment(ENVIRONMENTS / "small_room.toml")
    x, f = _samples(vehicle, np.random.default_rng(27))
    return vehicle, env, _fmu_side(vehicle), x, f


@pytest.fixture(scope="module")
def setup() -> Setup:
    return make_setup()


def _evaluate(fn: Callable[..., Any], *args: Any) -> np.ndarray:
    return np.asarray(fn.map(N_SAMPLES)(*args))  # type: ignore[attr-defined]


def _gap(a: np.ndarray, b: np.ndarray) -> float:
    """Largest |a − b| / (1 + |b|) over every sample and component."""
    return float(np.max(np.abs(a - b) / (1.0 + np.abs(b))))


def fmu_derivatives(names: tuple[str, ...], setup: Setup) -> np.ndarray:
    vehicle, env, fmu_side, x, f = setup
    return _evaluate(fmu_side, x, f, ca.repmat(_plant_vector(vehicle, env, names), 1, N_SAMPLES))


def gaps(names: tuple[str, ...], setup: Setup) -> dict[str, float]:
    """Largest gap of the NMPC's and identify's derivatives to the FMU's, and of the FMU's to the nominal's."""
    vehicle, env, _, x, f = setup
    reference = fmu_derivatives(names, setup)
    return {"nmpc": _gap(_evaluate(_nmpc_side(vehicle, env, names), x, f), reference),
            "identify": _gap(_evaluate(_identify_side(vehicle, env, names), x, f), reference),
            "effects": _gap(reference, fmu_derivatives((), setup))}


@pytest.mark.parametrize("names", COMBINATIONS, ids=["+".join(c) for c in COMBINATIONS])
def test_three_assemblies_give_the_same_derivatives(names: tuple[str, ...], setup: Setup) -> None:
    found = gaps(names, setup)
    assert found["effects"] > 1e-6, f"{names}: the effects change nothing here, the test would prove nothing"
    assert max(found["nmpc"], found["identify"]) <= TOLERANCE, f"{names}: derivative gaps to the FMU's model {found}"


MADE_UP = '''"""A made-up thrust modifier: every rotor makes gain x its force, and every other term sees it."""
import casadi as ca
from cosim.physics.effects import Candidate, Effect, Param


def _term(ctx, v):
    return sum((c * (v["gain"] - 1.0) * g for c, g in zip(ctx.columns, ctx.gamma)), ca.SX.zeros(6))


def _thrust(gamma, v, i, on):
    return v["gain"] * gamma if on is None else (1.0 + on * (v["gain"] - 1.0)) * gamma


EFFECT = Effect("made_up_gain", 65, "live", "made-up thrust gain", term=_term, config="MadeUpGain", thrust=_thrust,
                params=(Param("gain", 1.0, "1", "thrust gain", 0.5, 2.0),),
                candidates=(Candidate("made_up_gain", ("gain",), ("gain",), linear=True),))
'''
PROBE = """
import json, sys
import tests.test_vehicle_model_equivalence as t
t.SETTINGS["made_up_gain"] = {"gain": 0.9}
setup = t.make_setup()
cases = [("made_up_gain",), ("ground", "made_up_gain"), ("made_up_gain", "com_offset")]
out = {"+".join(n): t.gaps(n, setup) for n in cases}
both, ground, gain, nominal = (t.fmu_derivatives(n, setup) for n in [cases[1], ("ground",), cases[0], ()])
out["interaction"] = float(abs(both - ground - gain + nominal).max())
print(json.dumps(out))
"""


def test_a_made_up_modifier_reaches_every_model(tmp_path: Path) -> None:
    """A new module under cosim/physics/effects/ (in a copy of the package) is all a modifier needs: the FMU's
    model, the NMPC's and identify's include it, agree, and the proximity terms see its thrust."""
    shutil.copytree(REPO / "cosim", tmp_path / "cosim", ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "cosim" / "physics" / "effects" / "made_up_gain.py").write_text(MADE_UP)
    (tmp_path / "scenarios").symlink_to(REPO / "scenarios")  # the vehicle file, found beside the package
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(REPO)])}
    run = subprocess.run([sys.executable, "-c", PROBE], env=env, cwd=tmp_path, capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    found = json.loads(run.stdout.splitlines()[-1])
    assert found.pop("interaction") > 1e-6, "the ground effect does not see the modified thrust"
    for names, gap in found.items():
        assert gap["effects"] > 1e-6 and max(gap["nmpc"], gap["identify"]) <= TOLERANCE, (names, gap)
