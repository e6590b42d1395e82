"""Wall logs whose wall also tilts each rotor towards it, beyond the lever arm of its hub forces (a hub moment
about n × axis, :mod:`tests.independent_sim.moment_cases`): identify names the wall (either form) and explains
≥ 90 % of the true residual on every carrying axis and on the tilt axis (ty here: the wall is x = 1.5), and the
wall's moment column is what carries it; on the wall logs without a moment that column stays ~0."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim.config.environment import load_environment
from cosim.config.vehicle import load_vehicle
from cosim.identify import shapes
from cosim.identify.logs import read_log
from cosim.identify.residual import compute_residual
from cosim.identify.select import FittedEffect, Identification, identify
from tests.independent_sim import cases, moment_cases
from tests.independent_sim.cases import ENVIRONMENTS, VEHICLES, Case
from tests.test_identify_independent import AXES, explained_per_axis

TILT = AXES.index("ty")
K = shapes.n_bases()


def _identify(case: Case, path: Path) -> tuple[Identification, pd.DataFrame]:
    vehicle = load_vehicle(VEHICLES / case.vehicle)
    log = read_log(path, None, vehicle)
    ident = identify(compute_residual(log, vehicle, load_environment(ENVIRONMENTS / case.environment)))
    return ident, pd.read_parquet(path)


def _wall(ident: Identification) -> FittedEffect:
    return next(e for e in ident.effects if e.candidate.name == "wall")


def _without_moment(ident: Identification) -> list[FittedEffect]:
    """The chosen effects with the wall's moment column switched off (hub forces only)."""
    out = []
    for e in ident.effects:
        if e.candidate.name == "wall" and e.candidate.variant == "shape":
            theta = e.theta.copy()
            theta[2 * K:3 * K] = 0.0
            e = dataclasses.replace(e, theta=theta)
        out.append(e)
    return out


@pytest.mark.parametrize("name", list(moment_cases.CASES))
def test_wall_moment_is_named_and_every_axis_explained(name: str) -> None:
    case = moment_cases.CASES[name]
    ident, df = _identify(case, moment_cases.log_path(name))
    keys = {e.candidate.key.replace("~law", "") for e in ident.effects}
    assert keys == set(case.expected), (keys, ident.warnings, [r.chosen for r in ident.rounds])
    assert not ident.warnings, ident.warnings
    explained, carrying = explained_per_axis(ident, df)
    carrying[TILT] = True
    assert np.all(explained[carrying] >= 0.9), dict(zip(AXES, np.round(explained, 3)))
    wall = _wall(ident)
    if wall.candidate.variant == "shape":
        idx = np.flatnonzero(ident.residual.valid)
        s = ident.residual.samples
        truth = s.smooth(df[[f"truth_{a}" for a in AXES]].to_numpy()[:, 3:6])[idx, TILT - 3]
        rest = ident.prediction(idx, _without_moment(ident))[:, TILT]
        hub_forces_only = 1.0 - np.sqrt(np.mean((truth - rest) ** 2)) / np.sqrt(np.mean(truth**2))
        assert hub_forces_only < 0.9, hub_forces_only  # the moment column carries what the hub forces cannot
        assert wall.evidence["named_law"]["r2"] > 0.8


@pytest.mark.parametrize("name", ["hex_wall", "quad_wall"])
def test_no_moment_where_the_wall_has_none(name: str) -> None:
    ident, _ = _identify(cases.CASES[name], cases.log_path(name))
    wall = _wall(ident)
    assert wall.candidate.variant == "shape"
    idx = np.flatnonzero(ident.residual.valid)
    full = ident.prediction(idx)[:, TILT]
    rest = ident.prediction(idx, _without_moment(ident))[:, TILT]
    assert np.sqrt(np.mean((full - rest) ** 2)) <= 0.1 * np.sqrt(np.mean(full**2)), (name, wall.theta[2 * K:])
