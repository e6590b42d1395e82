"""GP feature / target sets: the thesis's two (§5.1.1), ours, and any other set named in a TOML file.

A set names the GP's inputs — NMPC states and inputs the controller can evaluate symbolically: ``px py pz``
(position), ``vx vy vz`` (world velocity), ``gamma*`` / ``gammaK`` (rotor forces, all or rotor K), ``u*`` /
``uK`` (their rates) — and its outputs, residual accelerations: ``ax ay az`` (body frame), ``alx aly alz``
(angular). A file adds sets or replaces built-in ones::

    [sets.rotor]                       # the extended set without u: γ explains rotor losses, u mostly the
    features = ["px", "py", "pz", "gamma*"]   # controller's own reaction in closed-loop data
    targets = ["ax", "ay", "az", "alx", "aly", "alz"]
"""

from __future__ import annotations

import re
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, field_validator

from cosim.config.errors import ConfigError
from cosim.config.loading import load_toml

FEATURES_PATTERN = re.compile(r"^(p[xyz]|v[xyz]|gamma(\*|[1-9][0-9]*)|u(\*|[1-9][0-9]*))$")
TARGETS = ("ax", "ay", "az", "alx", "aly", "alz")

BUILTIN: dict[str, tuple[list[str], list[str]]] = {
    "position": (["px", "py", "pz"], list(TARGETS)),
    "minimized": (["px", "py", "pz", "u*"], ["ax", "ay", "az"]),
    "extended": (["px", "py", "pz", "gamma*", "u*"], list(TARGETS)),
}


def _unique(values: list[str], what: str) -> list[str]:
    if len(set(values)) != len(values):
        raise ValueError(f"{what} listed twice: {sorted({v for v in values if values.count(v) > 1})}")
    return values


class FeatureSet(BaseModel):
    model_config = ConfigDict(extra="forbid")

    features: list[str] = Field(min_length=1)
    targets: list[str] = Field(min_length=1)

    @field_validator("features")
    @classmethod
    def _known_features(cls, v: list[str]) -> list[str]:
        bad = [f for f in v if not FEATURES_PATTERN.match(f)]
        if bad:
            raise ValueError(f"unknown feature(s) {bad} (known: px py pz vx vy vz gamma* gammaK u* uK)")
        return _unique(v, "feature")

    @field_validator("targets")
    @classmethod
    def _known_targets(cls, v: list[str]) -> list[str]:
        bad = [t for t in v if t not in TARGETS]
        if bad:
            raise ValueError(f"unknown target(s) {bad} (known: {' '.join(TARGETS)})")
        return _unique(v, "target")


class FeatureSetsFile(BaseModel):
    model_config = ConfigDict(extra="forbid")

    sets: dict[str, FeatureSet] = Field(min_length=1)


def feature_set(name: str, sets_file: Path | None = None) -> tuple[list[str], list[str]]:
    """(features, targets) of the set ``name``: from ``sets_file`` if it defines it, else a built-in one."""
    sets = dict(BUILTIN)
    if sets_file is not None:
        sets |= {k: (s.features, s.targets) for k, s in load_toml(sets_file, FeatureSetsFile).sets.items()}
    if name not in sets:
        raise ConfigError(f"unknown feature set {name!r} (known: {', '.join(sets)})",
                          path=sets_file, field=None if sets_file is None else "sets")
    features, targets = sets[name]
    return list(features), list(targets)
