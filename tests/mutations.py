"""Shared fuzzing of hand-written TOML files: every value replaced by junk, or its line dropped."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

MUTATIONS = ["nan", "inf", "-1", "0", "1e400", '"x"', "true", "[]", "[1.0]", "[[1.0]]", "{}", "{ a = 1 }"]


def mutants(lines: list[str], target: Path, junk_values: list[str] = MUTATIONS) -> Iterator[None]:
    """Write each mutant of ``lines`` to ``target`` in turn (yielding after each write)."""
    for n, line in enumerate(lines):
        key, sep, _ = line.partition("=")
        if not sep or line.lstrip().startswith("#"):
            continue
        for junk in [*junk_values, None]:
            mutant = lines.copy()
            mutant[n] = "" if junk is None else f"{key}= {junk}"
            target.write_text("\n".join(mutant))
            yield


def config_errors(lines: list[str], target: Path, load: Callable[[Path], object], error: type[Exception],
                  junk_values: list[str] = MUTATIONS) -> list[str]:
    """Load every mutant; any exception but ``error`` propagates (the test fails). The messages of the errors."""
    messages = []
    for _ in mutants(lines, target, junk_values):
        try:
            load(target)
        except error as err:
            messages.append(str(err))
    return messages
