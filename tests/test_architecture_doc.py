"""docs/architecture.md stays true: its package diagram is the import-linter "layers" contract of
pyproject.toml rendered (regenerate the block from this test's failure message), every package the contract
names has a line in the page's package table, and every repository path the page names exists."""

from __future__ import annotations

import re
import tomllib

from tests.master_helpers import REPO

DOC = REPO / "docs" / "architecture.md"
BEGIN, END = "<!-- layers: begin (generated from pyproject.toml) -->", "<!-- layers: end -->"


def layers() -> list[list[str]]:
    contracts = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]
    (contract,) = [c for c in contracts if c["id"] == "layers"]
    return [[name.strip() for name in layer.split("|")] for layer in contract["layers"]]


def rendered() -> str:
    """Top layer first; each layer may import only the layers below it (an arrow: 'imports')."""
    lines = ["```", "   (imports ▼: a layer may import only the layers below it)"]
    for i, layer in enumerate(layers()):
        if i:
            lines.append("        ▼")
        lines.append("   " + " · ".join(layer))
    lines += ["", "controllers/ ──► cosim.sdk, cosim.physics, cosim.config    benchmarks/, experiments/ ──► cosim.*"
              "    tests/ ──► anything", "```"]
    return "\n".join([BEGIN, *lines, END])


def test_the_diagram_is_the_layers_contract() -> None:
    text = DOC.read_text()
    assert BEGIN in text and END in text, "docs/architecture.md has no generated layers block"
    block = text[text.index(BEGIN):text.index(END) + len(END)]
    assert block == rendered(), "docs/architecture.md: replace the layers block with\n" + rendered()


def test_every_layered_package_is_described() -> None:
    text = DOC.read_text()
    described = set(re.findall(r"^\| `(cosim\.[a-z_]+)`", text, flags=re.M))
    named = {name for layer in layers() for name in layer}
    assert named == described, (sorted(named - described), sorted(described - named))


def test_every_path_named_exists() -> None:
    text = DOC.read_text()
    paths = set(re.findall(r"(?<![\w./-])((?:cosim|controllers|tests|benchmarks|experiments|scenarios|docs|fmus)/"
                           r"[\w./-]*[\w/])", text))
    modules = set(re.findall(r"`(cosim(?:\.[a-z_]+)+)", text))
    assert len(paths) >= 5 and len(modules) >= 20, (paths, modules)
    missing = sorted(p for p in paths if not (REPO / p.rstrip("/")).exists())
    missing += sorted(m for m in modules if not _resolves(m))
    assert not missing, missing


def _resolves(dotted: str) -> bool:
    """``cosim.a.b.name``: some prefix of at least two parts is a module or package, and the next part (if any)
    is a name it defines (an attribute: ``cosim.plant.build.build_plant``)."""
    parts = dotted.split(".")
    for n in range(len(parts), 1, -1):
        base = REPO.joinpath(*parts[:n])
        source = base.with_suffix(".py") if base.with_suffix(".py").exists() else base / "__init__.py"
        if source.exists():
            return n == len(parts) or re.search(rf"\b(def|class)? ?{parts[n]}\b", source.read_text()) is not None
    return False
