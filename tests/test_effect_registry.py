"""The effect registry: every list of effects derives from it, and each declared effect really works end to end.

The parametrised tests take their cases from the registry, so a newly declared effect is tested here at once
(and fails until it has a case in EXERCISE: how to make its wrench non-zero).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pytest
from fmpy import read_model_description

from cosim.config.effects import Effects
from cosim.config.environment import Environment, load_environment
from cosim.config.errors import ConfigError
from cosim.config.fmu_parameters import plant_parameters
from cosim.config.vehicle import Vehicle
from cosim.physics import registry
from cosim.physics.effects import AXES, EffectContext, RotorContext
from cosim.physics.prediction import PredictionModel, continuous_model, surfaces_of
from cosim.plant.fmi import FmiInstance
from tests.conftest import ENVIRONMENTS, REPO

WRENCH = ("fx", "fy", "fz", "tx", "ty", "tz")
#: Where each configurable wrench effect is non-zero: (initial position in small_room, section values).
EXERCISE: dict[str, tuple[tuple[float, float, float], dict[str, Any]]] = {
    "ground": ((0.0, 0.0, 0.25), {}),
    "ceiling": ((0.0, 0.0, 2.2), {}),
    "wall": ((1.3, 0.2, 1.2), {}),
    "turbulence": ((1.3, 0.2, 0.3), {}),
    "drag": ((0.0, 0.0, 1.2), {"wind": (1.5, -0.5, 0.2)}),
    "rotor_loss": ((0.0, 0.0, 1.2), {"efficiency": [1.0, 0.8, 1.0, 1.0, 0.9]}),
    "force_offset": ((0.0, 0.0, 1.2), {"offsets": [0.0, 0.0, 2.6, 0.0, 0.0, 2.6]}),
    "com_offset": ((0.0, 0.0, 1.2), {"offset": (0.02, -0.01, 0.0)}),
}
CONFIG_WRENCH = [e.name for e in registry.configurable() if e.wrench]


def test_docs_table_is_generated_from_the_registry() -> None:
    doc = (REPO / "docs" / "effects.md").read_text()
    assert doc == registry.markdown_table(), "stale: python -m cosim.physics.registry > docs/effects.md"


def test_every_configurable_wrench_effect_has_an_exercise() -> None:
    assert sorted(EXERCISE) == sorted(CONFIG_WRENCH)


def _number(text: str | None) -> float | None:
    return None if text is None else float(text)


@pytest.mark.parametrize("name", [e.name for e in registry.configurable()])
def test_config_section_matches_the_fmu_variables(name: str, fmu_path: Path) -> None:
    """The scenario section's defaults and ranges are the FMU's start values and min/max, variable by variable."""
    md = {v.name: v for v in read_model_description(str(fmu_path)).modelVariables}
    e = registry.effect(name)
    section = Effects().section(name)
    if e.fmu_enabled is not None:
        assert md[e.enabled_name].type == "Boolean"
        assert md[e.enabled_name].causality == "parameter" and md[e.enabled_name].variability == "tunable"
    for p in e.params:
        names = ([p.fmu_name(name, c=c) for c in AXES] if p.shape == "vec3"
                 else [p.fmu_name(name, i=i) for i in range(1, 9)] if p.shape == "rotor" else [p.fmu_name(name)])
        for k, fmu_name in enumerate(names):
            v = md[fmu_name]
            assert float(v.start) == p.component_default(k if p.shape == "vec3" else 0), fmu_name
            assert (_number(v.min), _number(v.max)) == (p.min, p.max), fmu_name
            assert v.unit == p.unit, fmu_name
        value = getattr(section, p.key)
        expected = p.default if p.shape != "rotor" else []
        assert (list(value) if p.shape != "scalar" else value) == (list(expected) if p.shape != "scalar" else expected)


@pytest.mark.parametrize("name", CONFIG_WRENCH)
def test_each_effect_alone_moves_only_its_own_wrench(name: str, fmu_path: Path, fiberthex: Vehicle,
                                                     small_room: Environment) -> None:
    position, values = EXERCISE[name]
    section = Effects().section(name).model_copy(update={"enabled": True, **values})
    effects = Effects(**{name: section})
    with FmiInstance(fmu_path) as fmu:
        fmu.configure(plant_parameters(fiberthex, small_room, effects, initial_position=position, seed=3))
        fmu.initialize()
        for _ in range(25):
            fmu.step(fiberthex.hover_forces(), 0.004)
        for e in registry.wrench_effects():
            w = np.array([fmu.get(f"{e.name}.{c}") for c in WRENCH])
            if e.name == name:
                assert np.max(np.abs(w)) > 1e-4, f"{name} enabled but its wrench is {w}"
            else:
                assert np.all(w == 0.0), f"{e.name} is {w} with only {name} enabled"


@pytest.mark.parametrize("name", [e.name for e in registry.deterministic()])
def test_prediction_model_effect_equals_the_plants(name: str, fmu_path: Path, fiberthex: Vehicle,
                                                   small_room: Environment) -> None:
    """PredictionModel.with_effects at the NMPC state gives the FMU's wrench of the same effect and parameters."""
    position, values = EXERCISE[name]
    section = Effects().section(name).model_copy(update={"enabled": True, **values})
    yaw = 0.3
    gamma = fiberthex.hover_forces() * 1.05
    with FmiInstance(fmu_path) as fmu:
        params = plant_parameters(fiberthex, small_room, Effects(**{name: section}), initial_position=position,
                                  initial_yaw=yaw)
        params |= {f"initial.gamma{i + 1}": float(g) for i, g in enumerate(gamma)}
        fmu.configure(params)
        fmu.initialize()
        plant = np.array([fmu.get(f"{name}.{c}") for c in WRENCH])
    given = {k: v for k, v in section.model_dump().items() if k != "enabled"}
    model = PredictionModel(fiberthex).with_effects({name: given}, small_room)
    x = np.r_[position, 0.0, 0.0, yaw, np.zeros(6), gamma]
    predicted = np.asarray(ca.evalf(model.effect_wrench(ca.DM(x), ca.DM.zeros(fiberthex.n_rotors)))).ravel()
    assert np.max(np.abs(plant)) > 1e-4
    np.testing.assert_allclose(predicted, plant, rtol=1e-9, atol=1e-12)


def test_prediction_model_without_effects_is_the_nominal_one(fiberthex: Vehicle) -> None:
    """No effects: the nominal expression (so the NMPC's generated code and build key stay); effects change it."""
    a = continuous_model(fiberthex)
    b = PredictionModel(fiberthex).with_effects({}).continuous()
    x = np.r_[0.1, 0.2, 1.0, 0.05, -0.02, 0.3, 0.1, 0.0, -0.1, 0.2, 0.1, 0.0, fiberthex.hover_forces()]
    u, d = np.linspace(-1, 1, 6), np.full(6, 0.1)
    np.testing.assert_array_equal(np.asarray(a(x, u, d)), np.asarray(b(x, u, d)))
    f = PredictionModel(fiberthex).with_effects({"ground": {}}, load_environment(ENVIRONMENTS / "small_room.toml"))
    assert not np.array_equal(np.asarray(f.continuous()(np.r_[x[:2], 0.25, x[3:]], u, d)),
                              np.asarray(a(np.r_[x[:2], 0.25, x[3:]], u, d)))


@pytest.mark.parametrize("effects", [{"turbulence": {}}, {"noise": {}}, {"ground": {"gain": 0.1}}, {"nope": {}}])
def test_prediction_model_refuses_what_it_cannot_include(effects: dict[str, Any], fiberthex: Vehicle) -> None:
    with pytest.raises(ValueError):
        PredictionModel(fiberthex).with_effects(effects)


def test_environment_vocabulary_is_the_registry_candidates(tmp_path: Path) -> None:
    names = registry.vocabulary()
    assert len(set(names)) == len(names)
    for name in names:
        per = {c.name: c.per for _, c in registry.candidates()}[name]
        extra = {"rotor": 1} if per == "rotor" else {}
        env = Environment(ceiling={"z": 2.5}, walls=[{"point": (1.5, 0, 0), "normal": (-1, 0, 0)}],
                          effects=[{"name": name, **extra}])
        assert env.effects[0].name == name
    bad = tmp_path / "bad.toml"
    bad.write_text('[[effects]]\nname = "levitation"\n')
    with pytest.raises(ConfigError, match="levitation"):
        load_environment(bad)


def test_prediction_digest_follows_the_expression(fiberthex: Vehicle, small_room: Environment) -> None:
    """The digest a trained residual records: equal for equal models, different when an effect is included."""
    nominal = PredictionModel(fiberthex)
    assert nominal.digest() == PredictionModel(fiberthex).with_effects({}).digest()
    assert nominal.digest() != nominal.with_effects({"ground": {}}, small_room).digest()


def test_candidate_terms_are_the_effect_laws(fiberthex: Vehicle) -> None:
    """A candidate's term at θ is the effect's own law at those parameters (what identification fits)."""
    from cosim.physics.effects.drag import drag_wrench

    e = registry.effect("drag")
    (c,) = e.candidates
    assert [b[1:] for b in registry.candidate_bounds(e, c)] == [(0.0, 100.0)] * 3 + [(-100.0, 100.0)] * 2
    assert c.fixed == ("wind_z",)  # a vertical wind would be a force bias in disguise: held, not fitted
    theta = [0.2, 0.25, 0.05, 1.0, -0.5]
    values = registry.candidate_values(e, c, theta, fiberthex.n_rotors, vec3=lambda v: ca.DM(v), fixed={"wind_z": 0.1})
    R, v = ca.DM(np.eye(3)), ca.DM([1.0, 0.5, -0.2])
    ctx = EffectContext(RotorContext(R, [], [], [], [], [], 0.1), surfaces_of(None), ca.DM.zeros(3), v, [], [])
    assert e.term is not None
    np.testing.assert_allclose(np.asarray(e.term(ctx, values)), np.asarray(drag_wrench(R, v, ca.DM([1.0, -0.5, 0.1]),
                                                                                         ca.DM(theta[:3]))))
    loss = registry.effect("rotor_loss")
    values = registry.candidate_values(loss, loss.candidates[0], [0.7], 6, rotor=2)
    assert values["efficiency"] == [1.0, 1.0, 0.7, 1.0, 1.0, 1.0]
    with pytest.raises(ValueError, match="per rotor"):
        registry.candidate_values(loss, loss.candidates[0], [0.7], 6)
