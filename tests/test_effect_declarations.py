"""Per-effect knowledge lives in the declarations (cosim/physics/effects/): identification and the closed loop
loop over the registry, so no effect name is spelled anywhere else in cosim/, and what the
declarations say about model files and scenario sections holds for every effect."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from cosim.config.effects import Effects
from cosim.config.model_file import VehicleCorrections
from cosim.physics import registry
from tests.conftest import REPO

COSIM = REPO / "cosim"
DECLARATIONS = COSIM / "physics" / "effects"
#: Literals equal to an effect name that mean something else there (file -> words), and why.
NOT_EFFECT_NAMES = {
    "cosim/config/environment.py": {"ceiling", "wall"},  # the geometry: the ceiling field, surface kinds/labels
    "cosim/scenario/room.py": {"ceiling"},  # a surface label of the geometry
    "cosim/viewing/scene.py": {"ceiling"},  # the environment file's ceiling surface, drawn in the 3D scene
    "cosim/fmu/build.py": {"wall"},  # ParamSpec.wall: which wall a geometry parameter belongs to
    "cosim/timing/benchmark.py": {"wall"},  # wall-clock timing
    "cosim/timing/history.py": {"wall"},  # wall-clock timing
    "cosim/gp/model_file.py": {"noise"},  # a Gaussian process's noise variance
    # Still effect names (scenario sections the reference results rescale to the vehicle): owned elsewhere.
    "cosim/fmu/reference_results.py": {"turbulence", "drag"},
}


def _docstrings(tree: ast.AST) -> set[int]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                out.add(id(first.value))
    return out


def effect_name_literals(path: Path, names: set[str]) -> list[tuple[int, str]]:
    """(line, literal) of every string constant in ``path`` equal to an effect or candidate name (docstrings,
    which only describe, excepted)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    skip = _docstrings(tree)
    return sorted((node.lineno, node.value) for node in ast.walk(tree)
                  if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in names
                  and id(node) not in skip)


def test_no_effect_name_literal_outside_the_declarations() -> None:
    names = set(registry.vocabulary()) | {e.name for e in registry.all_effects()}
    found = []
    for path in sorted(COSIM.rglob("*.py")):
        if DECLARATIONS in path.parents:
            continue
        rel = path.relative_to(REPO).as_posix()
        allowed = NOT_EFFECT_NAMES.get(rel, set())
        found += [f"{rel}:{line}: {word!r}" for line, word in effect_name_literals(path, names) if word not in allowed]
    assert not found, "effect names belong in cosim/physics/effects/ (derive them from the registry):\n" + "\n".join(
        found)


def test_the_scan_sees_a_literal(tmp_path: Path) -> None:
    """The scan is real: a hand-written name is found, a docstring mention is not."""
    src = tmp_path / "m.py"
    src.write_text('"""About rotor_loss."""\n\n\ndef f(name: str) -> bool:\n    """wall"""\n'
                   '    return name == "rotor_loss"\n')
    assert effect_name_literals(src, {"rotor_loss", "wall"}) == [(6, "rotor_loss")]


def test_hints_name_known_candidates_once() -> None:
    names = set(registry.vocabulary())
    pairs = [frozenset({c.name, other}) for _, c in registry.candidates() for other, _ in c.hints]
    assert all(p <= names and len(p) == 2 for p in pairs)
    assert pairs and len(pairs) == len(set(pairs))
    for _, c in registry.candidates():
        for other, text in c.hints:
            assert registry.hint(c.name, other) == registry.hint(other, c.name) == text


#: Identify-only terms no plant effect or vehicle field carries: model files record them, the plant leaves them out
#: (a quadratic airframe drag the FMU does not simulate; a thrust fading in time, and the plant keeps no clock).
REPORTED_ONLY = {"air_drag", "thrust_fade"}


def test_declarations_fit_the_model_file() -> None:
    """Vehicle corrections name the model file's [vehicle] fields; biases have a plant effect to carry them;
    every plant effect a candidate can be found as has a scenario section; fixed parameters name a source."""
    assert {c.vehicle_field for c in registry.corrections()} == set(VehicleCorrections.model_fields)
    assert registry.bias_carrier().name in Effects.model_fields
    for e, c in registry.candidates():
        assert e.config or c.vehicle_field or c.bias or c.name in REPORTED_ONLY, c.name
        assert len(c.fixed) == len(c.fixed_sources) and len(c.sources) in (0, len(c.params)), c.name
        for source in c.sources + c.fixed_sources:
            registry.source_param(e, source)
        assert (c.bounds is not None) == bool(c.vehicle_field), c.name


@pytest.mark.parametrize("name", [e.name for e in registry.deterministic() if e.candidates])
def test_scenario_section_round_trips_through_model_file_entries(name: str) -> None:
    """section -> entries (the closed loop's true model) -> section (the model file's plant settings)."""
    e = registry.effect(name)
    (c,) = e.candidates
    section = getattr(Effects(), name).model_dump() | {"enabled": True}
    for p in e.params:  # move every parameter off its default, inside its range (every other rotor's)
        value = section[p.key]
        bump = (lambda v: v * 0.9 + 0.01) if p.max is None or p.max > 1.0 else (lambda v: v * 0.9)
        if p.shape == "rotor":
            section[p.key] = [p.component_default() if i % 2 else bump(p.component_default()) for i in range(6)]
        else:
            section[p.key] = [bump(v) for v in value] if isinstance(value, (list, tuple)) else bump(value)
    section = getattr(Effects.model_validate({name: section}), name).model_dump()
    entries = registry.section_entries(e, c, section, n_rotors=6)
    assert entries
    back: dict[str, dict[str, object]] = {}
    for rotor, params in entries:
        registry.fold_entry(e, c, back, params, rotor, n_rotors=6)
    assert getattr(Effects.model_validate(back), name).model_dump() == section
    held = set(c.params) | set(c.fixed)
    assert all(set(params) <= held for _, params in entries)
