"""Dotted paths into a scenario document (``effects.force_offset.offsets``, ``reference.position[0]``): parsing
them, flattening TOML sub-tables into them, and setting the value a path names."""

from __future__ import annotations

import re
from typing import Any

from cosim.scenario.schema import Scenario

__all__ = ["ROOTS", "flatten", "format_path", "parse_path", "set_path"]

#: A dotted path with optional list indices: ``effects.force_offset.offsets``, ``reference.position[0]``.
_PATH = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(?:\[\d+\])*(?:\.[A-Za-z_][A-Za-z0-9_]*(?:\[\d+\])*)*")
_TOKEN = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]")
#: First path segments: the scenario's own fields, plus the alias for the active controller.
ROOTS = (*Scenario.model_fields, "controller")


def parse_path(path: str) -> tuple[str | int, ...]:
    """``"a.b[2].c"`` → ``("a", "b", 2, "c")``; ValueError if it is not a path into a scenario."""
    if not isinstance(path, str) or _PATH.fullmatch(path) is None:
        raise ValueError(f"{path!r} is not a dotted path such as 'effects.force_offset.offsets' or "
                         "'reference.position[0]'")
    tokens: list[str | int] = [m[1] if m[1] else int(m[2]) for m in _TOKEN.finditer(path)]
    if tokens[0] not in ROOTS:
        raise ValueError(f"{path!r}: unknown scenario field {tokens[0]!r} (known: {', '.join(ROOTS)})")
    return tuple(tokens)


def flatten(table: dict[str, Any], is_leaf: Any, prefix: str = "") -> dict[str, Any]:
    """Nested TOML tables (unquoted dotted keys) → dotted paths; ``is_leaf(value)`` stops the descent."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        path = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict) and not is_leaf(value):
            out.update(flatten(value, is_leaf, path))
        else:
            out[path] = value
    return out


def set_path(data: Any, tokens: tuple[str | int, ...], value: Any) -> None:
    """Set ``data[tokens…] = value``, creating missing tables; ValueError says where the path breaks."""
    node = data
    for depth, tok in enumerate(tokens):
        last = depth == len(tokens) - 1
        where = format_path(tokens[:depth]) or "the scenario"
        if isinstance(tok, int):
            if not isinstance(node, list):
                raise ValueError(f"{where} is not an array (cannot index [{tok}])")
            if not tok < len(node):
                raise ValueError(f"{where} has {len(node)} entries (no [{tok}])")
            if last:
                node[tok] = value
            else:
                node = node[tok]
        else:
            if not isinstance(node, dict):
                raise ValueError(f"{where} is not a table (cannot set {tok!r})")
            if last:
                node[tok] = value
            else:
                if node.get(tok) is None:
                    node[tok] = {}
                node = node[tok]


def format_path(tokens: tuple[str | int, ...]) -> str:
    """``("a", "b", 2, "c")`` → ``"a.b[2].c"``."""
    out = ""
    for t in tokens:
        out += f"[{t}]" if isinstance(t, int) else (f".{t}" if out else t)
    return out
