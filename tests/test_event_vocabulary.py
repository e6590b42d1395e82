"""The run log's event vocabulary is declared once (cosim/log/events.py): every kind the code logs is a member, every
member says how the story and the report mark it, every scenario event kind has one manipulator naming its schema
and the kind it is logged under."""

from __future__ import annotations

import ast
from pathlib import Path

from cosim.analysis.story import marks
from cosim.log.events import FAILOVER, MARKS, EventKind, mark_of
from cosim.master.manipulators import ScenarioManipulator, scenario_manipulators
from cosim.scenario.events import EVENT_ACTIONS, EVENT_MODELS

COSIM = Path(__file__).resolve().parents[1] / "cosim"


def _logging_calls() -> list[tuple[str, int, ast.expr]]:
    """(file, line, first argument) of every ``….event(…)`` and ``events.write(…)`` call in cosim/."""
    out = []
    for path in COSIM.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.args):
                continue
            f = node.func
            if f.attr == "event" or (f.attr == "write" and isinstance(f.value, ast.Name) and f.value.id == "events"):
                out.append((str(path.relative_to(COSIM.parent)), node.lineno, node.args[0]))
    return out


def test_every_kind_has_a_mark_entry() -> None:
    assert set(MARKS) == set(EventKind)


def test_code_logs_only_declared_kinds() -> None:
    calls = _logging_calls()
    assert len(calls) >= 20  # the master's event sites (the scan must find them to mean anything)
    for where, line, arg in calls:
        named = (isinstance(arg, ast.Attribute) and isinstance(arg.value, ast.Name) and arg.value.id == "EventKind"
                 and arg.attr in EventKind.__members__)
        own = isinstance(arg, ast.Attribute) and arg.attr == "logged"  # a manipulator's declared kind
        assert named or own, f"{where}:{line} logs {ast.unparse(arg)}, not an EventKind member"


def test_each_scenario_event_has_one_manipulator() -> None:
    made = scenario_manipulators(effects=None)  # type: ignore[arg-type]
    assert list(sorted(made)) == sorted(EVENT_ACTIONS)
    assert {type(m).schema for m in made.values()} == set(EVENT_MODELS)
    for m in made.values():
        assert isinstance(m, ScenarioManipulator)
        assert m.logged in MARKS


def test_marks_follow_the_declaration() -> None:
    events = [{"event": "set_effect", "t": 4.0, "effect": "force_offset", "params": {"enabled": True}},
              {"event": "swap", "t": 8.0, "source": "event", "from": "a", "to": "b"},
              {"event": "swap", "t": 9.0, "source": "failover", "from": "b", "to": "a", "reason": "lost"},
              {"event": "overrun", "t": 9.5, "controller": "a"},
              {"event": "not_a_kind", "t": 9.6}]
    got = marks(events)
    assert [(m.t, m.kind, m.color) for m in got] == [
        (4.0, "effect", MARKS[EventKind.SET_EFFECT].color),  # type: ignore[union-attr]
        (8.0, "swap", MARKS[EventKind.SWAP].color),  # type: ignore[union-attr]
        (9.0, "failover", FAILOVER.color)]
    assert got[0].text == "force_offset on" and got[2].text == "failover b → a (lost)"
    assert mark_of({"event": "overrun"}) is None and mark_of({"event": "not_a_kind"}) is None
