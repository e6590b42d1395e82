"""What the GP's hyperparameters are fitted on (cosim/gp/train.py ``hyper_spacing_s``): real gpytorch training on
a small synthetic residual whose noise is correlated in time, as turbulence met along a flight path is."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.gp.dataset import Dataset
from cosim.gp.train import train_gp

REPO = Path(__file__).resolve().parents[1]
PERIOD = 0.004  # s
STRIDE = 10  # ticks per window


def passes(seed: int = 0, duration: float = 40.0) -> Dataset:
    """Passes back and forth along x, each at a slightly different y; the residual depends on x only (an edge),
    plus Ornstein-Uhlenbeck noise (corner 1 Hz, as the plant's turbulence) and white noise; window means over
    ``STRIDE`` ticks, one window starting at every tick (overlapping, as build_dataset makes them)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, PERIOD)
    x = np.sin(2 * np.pi * t / 4.0)
    y = 0.1 * np.sin(2 * np.pi * t / 21.2)
    a = 2 * np.pi * 1.0
    ou = np.zeros_like(t)
    white = rng.normal(size=len(t))
    for k in range(1, len(t)):
        ou[k] = ou[k - 1] * (1 - a * PERIOD) + np.sqrt(2 * a * PERIOD) * white[k]
    residual = 0.5 * np.tanh(x / 0.1) + 0.3 * ou + 0.5 * rng.normal(size=len(t))
    c = np.concatenate([[0.0], np.cumsum(residual)])
    k = np.arange(len(t) - STRIDE)
    mid = k + STRIDE // 2
    return Dataset(np.column_stack([x[mid], y[mid]]), ((c[k + STRIDE] - c[k]) / STRIDE)[:, None], ["px", "py"],
                   ["ax"], t[mid], None, STRIDE * PERIOD)


def test_decorrelated_samples_are_spaced_and_never_overlap() -> None:
    data = passes(duration=4.0)
    data.run = np.repeat([0, 1], [len(data.t) // 2, len(data.t) - len(data.t) // 2])  # two runs
    for spacing in (0.01, 0.25):  # below the window (0.04 s): the window sets the gap
        rows = data.decorrelated(spacing)
        gap = max(spacing, data.window_s)
        for run in (0, 1):
            t = data.t[rows][data.run[rows] == run]
            assert len(t) > 0.8 * (np.ptp(data.t[data.run == run]) / gap)  # about one per gap, no fewer
            assert np.all(np.diff(t) >= gap - 1e-9)
    np.testing.assert_array_equal(data.decorrelated(0.0), np.arange(len(data.t)))


def test_hyperparameters_on_spaced_samples_do_not_read_the_noise_as_structure() -> None:
    """On every (overlapping) window the marginal likelihood explains the turbulence of each pass by a lateral
    lengthscale of ~5 cm (the residual does not depend on y at all); on samples 0.25 s apart it is over twice
    as long. Measured with this seed: 0.055 m against 0.129 m."""
    data = passes()
    lateral = {}
    for spacing in (0.0, 0.25):
        model, report = train_gp(data, inducing=30, iters=60, hyper_spacing_s=spacing)
        lateral[spacing] = float(model.outputs[0].lengthscale[1] * model.x_std[1])
        assert model.header["hyper_spacing_s"] == spacing
        if spacing:
            assert report["hyperparameter_samples"] < len(data.t) * 0.8 * 0.05
    assert lateral[0.25] > 1.5 * lateral[0.0], lateral


def test_too_few_spaced_samples_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="apart for the hyperparameters"):
        train_gp(passes(duration=4.0), inducing=10, iters=2, hyper_spacing_s=1.0)


def test_feature_sets_named_in_a_file(tmp_path: Path) -> None:
    from cosim.config.errors import ConfigError
    from cosim.gp.feature_sets import feature_set

    assert feature_set("minimized") == (["px", "py", "pz", "u*"], ["ax", "ay", "az"])
    assert feature_set("rotor", REPO / "scenarios/gp/feature_sets.toml")[0] == ["px", "py", "pz", "gamma*"]
    good = tmp_path / "sets.toml"
    good.write_text('[sets.mine]\nfeatures = ["pz", "vz", "gamma3"]\ntargets = ["az"]\n')
    assert feature_set("mine", good) == (["pz", "vz", "gamma3"], ["az"])
    assert feature_set("position", good)[0] == ["px", "py", "pz"]  # the built-ins stay
    with pytest.raises(ConfigError, match=r"sets.toml: sets: unknown feature set 'other' \(known: .*mine"):
        feature_set("other", good)
    bad = tmp_path / "bad.toml"
    bad.write_text('[sets.mine]\nfeatures = ["pz", "speed"]\ntargets = ["az", "az"]\n')
    with pytest.raises(ConfigError, match=r"bad.toml: sets.mine.features: .*unknown feature\(s\) \['speed'\]"):
        feature_set("mine", bad)
    bad.write_text('[sets.mine]\nfeatures = ["pz"]\ntargets = ["az", "az"]\n')
    with pytest.raises(ConfigError, match=r"sets.mine.targets: .*target listed twice"):
        feature_set("mine", bad)
