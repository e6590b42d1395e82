"""What made ``cosim identify`` fast must not change its numbers: the numpy stand-ins for the scipy filters give
scipy's results, and the search on cached linearisations scores every visited effect set as the exact evaluation
does and picks the same set (an independent-simulator log with a smoothed, nonlinear proximity law in the pool)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import correlate1d, uniform_filter1d
from scipy.signal import lfilter, savgol_coeffs

from cosim.config.environment import load_environment
from cosim.config.vehicle import load_vehicle
from cosim.identify import search, select
from cosim.identify.logs import read_log
from cosim.identify.residual import compute_residual
from cosim.identify.samples import correlate_nearest, lag_filter, moving_average, savgol_derivative
from tests.independent_sim.cases import CASES, ENVIRONMENTS, VEHICLES, log_path


def test_numpy_filters_give_scipys_numbers() -> None:
    rng = np.random.default_rng(3)
    for window, order, h in ((21, 2, 0.01), (5, 2, 0.004), (41, 3, 0.002)):
        ref = savgol_coeffs(window, order, deriv=1, delta=h, use="dot")
        assert np.allclose(savgol_derivative(window, order, h), ref, rtol=1e-12, atol=0.0)
    for n in (1, 5, 31, 32, 33, 12007):
        x = rng.normal(size=(n, 6))
        for a in (0.0, 4.5e-5, 0.72, 0.999):
            assert np.allclose(lag_filter(x, a), lfilter([0.0, 1.0 - a], [1.0, -a], x, axis=0), atol=1e-12)
    for length in (1, 2, 20, 21):
        w = rng.normal(size=length)
        for shape in ((300,), (300, 3, 4), (7, 2)):
            x = rng.normal(size=shape)
            assert np.allclose(correlate_nearest(x, w), correlate1d(x, w, axis=0, mode="nearest"), atol=1e-12)
    for size in (1, 2, 5, 10, 21):
        x = rng.normal(size=200)
        assert np.allclose(moving_average(x, size), uniform_filter1d(x, size), atol=1e-12)


@pytest.mark.parametrize("name", ["hex_ground_com"])
def test_linearised_search_scores_and_picks_as_the_exact_one(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    case = CASES[name]
    vehicle = load_vehicle(VEHICLES / case.vehicle)
    residual = compute_residual(read_log(log_path(name), None, vehicle), vehicle,
                                load_environment(ENVIRONMENTS / case.environment))
    assert any(not c.linear and c.smooth for c in residual.library)  # a law the linearisation stands in for
    memos: list[dict[frozenset[str], np.ndarray]] = []
    init = search.CrossValidation.__init__

    def recording(self: search.CrossValidation, *args: object, **kwargs: object) -> None:
        init(self, *args, **kwargs)  # type: ignore[arg-type]
        memos.append(self.memo)

    monkeypatch.setattr(search.CrossValidation, "__init__", recording)
    fast = select.identify(residual)
    linearised = memos[-1]
    exact_evaluator = select._Evaluator(residual)
    monkeypatch.setattr(select._Linearised, "__call__",
                        lambda self, cand, idx, theta: exact_evaluator(cand, idx, theta))
    exact = select.identify(residual)
    scored = memos[-1]
    assert [e.candidate.key for e in fast.effects] == [e.candidate.key for e in exact.effects]
    assert set(linearised) == set(scored)
    worst = max(float(np.max(np.abs(linearised[k] - scored[k]) / scored[k])) for k in scored)
    assert worst < 1e-3, worst
    for a, b in zip(fast.effects, exact.effects):  # the final fit is exact either way
        assert np.allclose(a.theta, b.theta, rtol=1e-9, atol=1e-12)
