"""The one GP trainer (gpytorch SGPR, ARD squared-exponential kernel, hyperparameters by marginal likelihood):
one sparse GP per output of a :class:`~cosim.gp.dataset.Dataset`, whoever built it (``cosim train-gp`` from run
logs, ``cosim identify``'s "what is left" stage from its residual), into the one :class:`~cosim.gp.model.GPModel`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from cosim.gp.dataset import Dataset
from cosim.gp.model import FORMAT, SCHEMA, GPModel, OutputGP

#: Held-out RMSE reduction below which an output is left out: each used output costs the NMPC M exponentials per
#: shooting node. It trades accuracy for solve time: on turbulent proximity data even a perfect model gains little
#: held-out RMSE (the rest is turbulence and sensor noise: 5-8 % on a 0.05 m/s² wall pull), so 5 % pruned a learned
#: output there (wall pass: a_x at 4.7 %; `make beyond` uses 2 %), while at 2 % the thesis case's extended GP
#: took three angular outputs with 3-4 % gain and its solve time went from 1.0 to 2.4 ms.
MIN_GAIN = 0.05


def train_gp(data: Dataset, inducing: int = 100, iters: int = 150, heldout_fraction: float = 0.2,
             seed: int = 0, progress: Callable[[int, int], None] | None = None,
             min_gain: float = MIN_GAIN, min_position_lengthscale: float = 0.0,
             hyper_spacing_s: float = 0.0) -> tuple[GPModel, dict[str, Any]]:
    """Fit one SGPR per output on the first part of the data (time order), report RMSE on the rest.

    An output whose held-out RMSE the GP does not reduce by ``min_gain`` is marked unused: it would cost the
    NMPC M exponentials per node and contribute only noise. Position features' lengthscales are kept above
    ``min_position_lengthscale`` (m; 0: no floor).

    ``hyper_spacing_s`` > 0: the hyperparameters and inducing points are fitted on a subset of samples at least
    that far apart (and never overlapping windows, :meth:`Dataset.decorrelated`), the posterior then on every
    training sample. Overlapping windows and turbulence correlated over ~0.2 s make neighbouring samples nearly
    equal; on all of them the marginal likelihood reads the turbulence met along each path as spatial
    structure and picks lengthscales of a few cm (measured on the edge pass: 5 cm in y and z, where the
    ground effect does not vary with y at all).
    """
    import torch

    torch.manual_seed(seed)
    n = len(data.features)
    if n < 20:
        raise ValueError(f"only {n} training samples: fly longer runs")
    split = int(n * (1 - heldout_fraction))
    order = np.argsort(data.t, kind="stable")
    X, Y = data.features[order], data.targets[order]
    x_mean, x_std = X[:split].mean(0), X[:split].std(0) + 1e-6
    y_std = Y[:split].std(0) + 1e-9
    Xn = torch.tensor((X - x_mean) / x_std, dtype=torch.float64)
    hyper_rows = _hyper_rows(data, order, split, hyper_spacing_s)
    floor = np.array([min_position_lengthscale if name in ("px", "py", "pz") else 0.0
                      for name in data.feature_names]) / x_std  # in the normalised features' units
    tick = _ticker(len(data.target_names) * iters, progress)
    outputs: list[OutputGP] = []
    rmse_before, rmse_after = {}, {}
    for k, name in enumerate(data.target_names):
        y = torch.tensor(Y[:, k] / y_std[k], dtype=torch.float64)
        xt, yt = Xn[:split], y[:split]
        z0 = xt[torch.randperm(split)[: min(inducing, split)]].clone()
        posterior, pred = _fit_output(xt, yt, z0, Xn[split:], iters, tick, floor, hyper_rows)
        Z, alpha, ls, sf2, sn2, c, var_matrix = posterior
        true = Y[split:, k]
        rmse_before[name] = float(np.sqrt(np.mean(true**2)))
        rmse_after[name] = float(np.sqrt(np.mean((true - pred * y_std[k]) ** 2)))
        used = rmse_after[name] < (1.0 - min_gain) * rmse_before[name]
        outputs.append(OutputGP(name, Z, alpha, ls, sf2, sn2, c, var_matrix, used))
    report = {"samples": n, "train": split, "heldout": n - split, "rmse_before": rmse_before,
              "rmse_after": rmse_after, "used": [o.name for o in outputs if o.used]}
    report["hyperparameter_samples"] = len(hyper_rows)
    header = {"format": FORMAT, "schema": SCHEMA, "features": data.feature_names, "targets": data.target_names,
              "inducing": inducing, "iterations": iters, "min_position_lengthscale_m": min_position_lengthscale,
              "hyper_spacing_s": hyper_spacing_s,
              "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), **report}
    return GPModel(header, outputs, x_mean, x_std, y_std), report


def _hyper_rows(data: Dataset, order: np.ndarray, split: int, hyper_spacing_s: float) -> Any:
    """Indices (into the time-ordered training rows) of the samples the hyperparameters are fitted on."""
    import torch

    in_subset = np.zeros(len(data.features), dtype=bool)
    in_subset[data.decorrelated(hyper_spacing_s)] = True
    hyper_rows = torch.tensor(np.flatnonzero(in_subset[order][:split]))
    if len(hyper_rows) < 20:
        raise ValueError(f"only {len(hyper_rows)} training samples {hyper_spacing_s} s apart for the "
                         "hyperparameters: fly longer runs or lower the spacing")
    return hyper_rows


def _ticker(total: int, progress: Callable[[int, int], None] | None) -> Callable[[], None]:
    """One call per optimiser iteration, reported to ``progress`` as (done, total) over all outputs."""
    done = 0

    def tick() -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total)

    return tick


def _fit_output(xt: Any, yt: Any, z0: Any, x_eval: Any, iters: int, tick: Callable[[], None],
                floor: np.ndarray, hyper_rows: Any) -> tuple[Any, Any]:
    """Train one SGPR (marginal likelihood, Adam) on the rows ``hyper_rows`` of (xt, yt); return its posterior
    on all of them in closed form, and predictions at ``x_eval``."""
    import gpytorch
    import torch

    xh, yh = xt[hyper_rows], yt[hyper_rows]
    likelihood = gpytorch.likelihoods.GaussianLikelihood()
    model = _Sgpr(xh, yh, z0, likelihood, torch.tensor(floor, dtype=torch.float64)).double()
    # Start the constant mean at the targets' mean: a residual is often mostly an offset (a constant force) that
    # Adam would otherwise take most of its iterations to reach, leaving the kernel to fake it locally.
    model.mean_module.initialize(constant=float(yh.mean()))
    model.train()
    likelihood.train()
    opt = torch.optim.Adam(model.parameters(), lr=0.05)
    mll = gpytorch.mlls.ExactMarginalLogLikelihood(likelihood, model)
    for _ in range(iters):
        opt.zero_grad()
        loss = -mll(model(xh), yh)
        loss.backward()
        opt.step()
        tick()
    with torch.no_grad():
        z = model.covar_module.inducing_points.detach()
        ls = model.base.base_kernel.lengthscale.detach().reshape(-1)
        sf2 = float(model.base.outputscale.detach())
        sn2 = float(likelihood.noise.detach())
        c = float(model.mean_module.constant.detach())
        kzz = model.base(z, z).to_dense() + 1e-8 * torch.eye(len(z), dtype=torch.float64)
        kzx = model.base(z, xt).to_dense()
        sigma = torch.linalg.inv(kzz + kzx @ kzx.T / sn2)
        alpha = sigma @ kzx @ (yt - c) / sn2
        var_matrix = torch.linalg.inv(kzz) - sigma
        pred = model.base(x_eval, z).to_dense() @ alpha + c
    return (z.numpy(), alpha.numpy(), ls.numpy(), sf2, sn2, c, var_matrix.numpy()), pred.numpy()


def _sgpr_class() -> type:
    import gpytorch

    class Sgpr(gpytorch.models.ExactGP):
        """SGPR (Titsias): an exact-GP wrapper around an inducing-point kernel."""

        def __init__(self, x: Any, y: Any, z0: Any, likelihood: Any, floor: Any) -> None:
            super().__init__(x, y, likelihood)
            self.mean_module = gpytorch.means.ConstantMean()
            rbf = gpytorch.kernels.RBFKernel(ard_num_dims=x.shape[1],
                                             lengthscale_constraint=gpytorch.constraints.GreaterThan(floor))
            self.base = gpytorch.kernels.ScaleKernel(rbf)
            self.covar_module = gpytorch.kernels.InducingPointKernel(self.base, inducing_points=z0,
                                                                     likelihood=likelihood)

        def forward(self, x: Any) -> Any:
            return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))

    return Sgpr


def _Sgpr(x: Any, y: Any, z0: Any, likelihood: Any, floor: Any) -> Any:  # noqa: N802 - a class factory
    return _sgpr_class()(x, y, z0, likelihood, floor)
