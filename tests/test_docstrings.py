"""Docstrings stay short: a module, class or function docstring says what and why in at most 15 lines; the
long explanations, history and measured numbers live in docs/ and commit messages."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("cosim", "controllers", "benchmarks", "experiments")
MAX_LINES = 15

#: File-format references: the format is documented where it is parsed, in full.
FORMAT_REFERENCES = {
    "cosim/config/motor.py",
    "cosim/config/model_file.py",
    "cosim/identify/formats/presets.py",  # the firmware motor-layout tables (PX4, ArduPilot, Crazyflie)
    "cosim/physics/effects/__init__.py",  # the effect-declaration format (Candidate's fields)
    "cosim/scenario/schema.py",
    "cosim/sweep/spec.py",
}
def long_docstrings(source: str, limit: int = MAX_LINES) -> list[tuple[str, int, int]]:
    """(name, line, docstring lines) of every module, class and function docstring of ``source`` over ``limit``."""
    tree = ast.parse(source)
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        doc = ast.get_docstring(node, clean=True)
        if doc is not None and len(doc.splitlines()) > limit:
            found.append((getattr(node, "name", "<module>"), getattr(node, "lineno", 1), len(doc.splitlines())))
    return found


def _checked_files() -> list[Path]:
    files = [f for package in PACKAGES for f in sorted((REPO / package).rglob("*.py"))]
    return [f for f in files if not _exempt(f.relative_to(REPO).as_posix())]


def _exempt(path: str) -> bool:
    return path in FORMAT_REFERENCES


def test_no_docstring_is_longer_than_15_lines() -> None:
    files = _checked_files()
    assert len(files) > 100  # the scan found the packages
    over = [f"{f.relative_to(REPO)}:{line} {name}: {n} lines" for f in files
            for name, line, n in long_docstrings(f.read_text(encoding="utf-8"))]
    assert not over, "docstrings over 15 lines (move the detail to docs/):\n" + "\n".join(over)


@pytest.mark.parametrize("path", sorted(FORMAT_REFERENCES))
def test_every_exemption_names_an_existing_file(path: str) -> None:
    assert (REPO / path).is_file()


def test_the_scan_finds_a_long_docstring_of_each_kind() -> None:
    body = "\n".join(f"line {i}" for i in range(16))
    source = f'"""{body}"""\n\nclass A:\n    """{body}"""\n\n    def f(self) -> None:\n        """{body}"""\n'
    assert [(name, n) for name, _, n in long_docstrings(source)] == [("<module>", 16), ("A", 16), ("f", 16)]
    assert long_docstrings('"""one\n\nthree"""\n', limit=3) == []
