"""What is left: a sparse GP of the residual that no identified effect explains.

SGPR (Titsias 2009, the collapsed variational bound gpytorch's ``InducingPointKernel`` optimises), one
independent output per target, batched: gpytorch ``ScaleKernel(RBFKernel(ard_num_dims=d))``, ``ConstantMean``
and ``GaussianLikelihood`` modules with batch shape (n_targets,), ≤ 100 inducing points per output initialised
on a time-strided subset of the training points, hyperparameters and inducing points by Adam on the bound, on
standardised features and targets. The bound is written out here (O(n m²)) rather than through
``InducingPointKernel`` + ``ExactMarginalLogLikelihood``, whose backward pass was 5–10x slower on this problem,
and all targets train in one batched graph.

Saved as two files (the GP-NMPC consumes exactly this):

``<name>.json`` — the header::

    {"format": "cosim-residual-gp/1", "weights": "<name>.pt",
     "features": ["px", "py", "pz", "vx", "vy", "vz"],      # world position (m), world velocity (m/s)
     "targets": ["fx", "fy", "fz", "tx", "ty", "tz"],        # body-frame residual force (N) / torque (N m)
     "feature_mean": [...], "feature_std": [...],            # x_n = (x − mean) / std
     "target_mean": [...], "target_std": [...],              # y = mean + std · y_n
     "inducing_points": 100, "kernel": "...", "frame": "body", "units": {...},
     "vehicle": "fiberthex", "vehicle_file": "...", "source_log": "...", "model_file": "...",
     "hyperparameters": {"fz": {"lengthscale": [...], "outputscale": s², "noise": σ², "mean": c}, ...},
     "training": {"points": n, "iterations": k, "heldout_rmse_before": {...}, "heldout_rmse_after": {...}}}

``<name>.pt`` — ``torch.save({"state_dict": module.state_dict(), "alpha": (T, M), "var_matrix": (T, M, M)})``:
the batched module's parameters (kernel, mean, likelihood, inducing points ``inducing`` (T, M, d)) and the
closed-form posterior in standardised units, so prediction needs no training data:
``mean_n(x) = c + k(x, Z) α``, ``var_n(x) = s² − k(x, Z) V k(Z, x) + σ²`` with ``k(x, Z) = s² exp(−½ Σ_d
((x_d − Z_d)/ℓ_d)²)``, ``α = σ⁻² Σ K_ZX (y − c)``, ``Σ = (K_ZZ + σ⁻² K_ZX K_XZ)⁻¹``, ``V = K_ZZ⁻¹ − Σ``.

The residual is what remains *after* the model file's effects: a consumer adds the GP to the augmented model.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gpytorch
import numpy as np
import torch

from cosim.config.errors import ConfigError
from cosim.identify.residual import AXES, Residual, rms

FORMAT = "cosim-residual-gp/1"
FEATURES = ("px", "py", "pz", "vx", "vy", "vz")
MAX_INDUCING = 100
_JITTER = 1e-6


class BatchSGPR(torch.nn.Module):
    """Independent SGPRs for T targets sharing the inputs (gpytorch modules with batch shape (T,))."""

    def __init__(self, n_targets: int, inducing: torch.Tensor) -> None:
        super().__init__()
        batch = torch.Size([n_targets])
        d = inducing.shape[-1]
        self.kernel = gpytorch.kernels.ScaleKernel(gpytorch.kernels.RBFKernel(ard_num_dims=d, batch_shape=batch),
                                                   batch_shape=batch)
        self.mean = gpytorch.means.ConstantMean(batch_shape=batch)
        self.likelihood = gpytorch.likelihoods.GaussianLikelihood(batch_shape=batch)
        self.inducing = torch.nn.Parameter(inducing.clone())
        self.n_targets = n_targets

    def _noise(self) -> torch.Tensor:
        return self.likelihood.noise.reshape(self.n_targets)

    def bound(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Titsias' collapsed lower bound on log p(y), per target, divided by n. x (n, d), y (T, n)."""
        n, m = x.shape[0], self.inducing.shape[-2]
        s2 = self._noise()
        eye = torch.eye(m, dtype=x.dtype)
        L = torch.linalg.cholesky(self.kernel(self.inducing).to_dense() + _JITTER * eye)
        kzx = self.kernel(self.inducing, x.expand(self.n_targets, n, x.shape[-1])).to_dense()
        A = torch.linalg.solve_triangular(L, kzx, upper=False) / s2.sqrt()[:, None, None]
        LB = torch.linalg.cholesky(eye + A @ A.transpose(-1, -2))
        r = y - self.mean.constant.reshape(self.n_targets, 1)
        c = torch.linalg.solve_triangular(LB, A @ r.unsqueeze(-1), upper=False).squeeze(-1) / s2.sqrt()[:, None]
        out = (-0.5 * n * math.log(2 * math.pi) - torch.log(torch.diagonal(LB, dim1=-2, dim2=-1)).sum(-1)
               - 0.5 * n * torch.log(s2) - 0.5 * (r * r).sum(-1) / s2 + 0.5 * (c * c).sum(-1)
               - 0.5 * n * self.kernel.outputscale.reshape(self.n_targets) / s2 + 0.5 * (A * A).sum((-1, -2)))
        return out / n

    @torch.no_grad()
    def posterior(self, x: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(α (T, M), V (T, M, M)) of the closed-form SGPR posterior (module docstring)."""
        s2 = self._noise()[:, None, None]
        m = self.inducing.shape[-2]
        kzz = self.kernel(self.inducing).to_dense() + _JITTER * torch.eye(m, dtype=x.dtype)
        kzx = self.kernel(self.inducing, x.expand(self.n_targets, *x.shape)).to_dense()
        sigma = torch.linalg.inv(kzz + kzx @ kzx.transpose(-1, -2) / s2)
        r = y - self.mean.constant.reshape(self.n_targets, 1)
        alpha = (sigma @ (kzx @ r.unsqueeze(-1))).squeeze(-1) / s2[:, :, 0]
        return alpha, torch.linalg.inv(kzz) - sigma

    @torch.no_grad()
    def predict(self, x: torch.Tensor, alpha: torch.Tensor, var_matrix: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """Standardised mean and variance (T, n) at x (n, d)."""
        kxz = self.kernel(x.expand(self.n_targets, *x.shape), self.inducing).to_dense()
        mean = (kxz @ alpha.unsqueeze(-1)).squeeze(-1) + self.mean.constant.reshape(self.n_targets, 1)
        quad = torch.einsum("tnm,tmk,tnk->tn", kxz, var_matrix, kxz)
        var = self.kernel.outputscale.reshape(self.n_targets, 1) - quad + self._noise()[:, None]
        return mean, var.clamp_min(0.0)


def features(residual: Residual, idx: np.ndarray) -> np.ndarray:
    """(M, 6) GP inputs at samples ``idx``: world position and velocity."""
    s = residual.samples
    return np.hstack([s.p[idx], s.v[idx]])


@dataclass
class ResidualGP:
    """A trained residual GP: its header (module docstring), module and closed-form posterior."""

    header: dict[str, Any]
    module: BatchSGPR
    alpha: torch.Tensor
    var_matrix: torch.Tensor

    def predict(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and variance (M, n_targets) in physical units at raw features ``x`` (M, d)."""
        h = self.header
        xn = torch.as_tensor((x - np.array(h["feature_mean"])) / np.array(h["feature_std"]), dtype=torch.float64)
        mean, var = self.module.predict(xn, self.alpha, self.var_matrix)
        std = np.array(h["target_std"])
        return mean.numpy().T * std + np.array(h["target_mean"]), var.numpy().T * std**2

    def save(self, json_path: str | Path) -> Path:
        path = Path(json_path)
        path.parent.mkdir(parents=True, exist_ok=True)
        weights = path.with_suffix(".pt")
        self.header["weights"] = weights.name
        torch.save({"state_dict": self.module.state_dict(), "alpha": self.alpha, "var_matrix": self.var_matrix},
                   weights)
        path.write_text(json.dumps(self.header, indent=2) + "\n")
        return path


def _hyper(module: BatchSGPR, targets: tuple[str, ...]) -> dict[str, Any]:
    ls = module.kernel.base_kernel.lengthscale.detach().reshape(len(targets), -1).numpy()
    out = module.kernel.outputscale.detach().reshape(-1).numpy()
    noise = module._noise().detach().numpy()
    c = module.mean.constant.detach().reshape(-1).numpy()
    return {t: {"lengthscale": ls[k].tolist(), "outputscale": float(out[k]), "noise": float(noise[k]),
                "mean": float(c[k])} for k, t in enumerate(targets)}


@contextlib.contextmanager
def _single_thread() -> Iterator[None]:
    """Small dense algebra: one thread is faster, and far faster on a loaded machine (no oversubscription)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def fit_residual_gp(residual: Residual, remaining: np.ndarray, *, iterations: int = 60, max_points: int = 600,
                    inducing: int = MAX_INDUCING, targets: tuple[str, ...] = AXES, seed: int = 0,
                    provenance: dict[str, str] | None = None) -> ResidualGP:
    """Train on the fit part of ``remaining`` (N, 6), the residual after the identified effects; the header
    records the held-out RMS before and after subtracting the GP's mean."""
    torch.manual_seed(seed)
    idx = np.flatnonzero(residual.fit)
    idx = idx[:: max(1, int(np.ceil(len(idx) / max_points)))]
    x_raw = features(residual, idx)
    x_mean, x_std = x_raw.mean(axis=0), np.maximum(x_raw.std(axis=0), 1e-6)
    cols = [AXES.index(t) for t in targets]
    y_raw = remaining[idx][:, cols]
    y_mean, y_std = y_raw.mean(axis=0), np.maximum(y_raw.std(axis=0), 1e-12)
    x = torch.as_tensor((x_raw - x_mean) / x_std, dtype=torch.float64)
    y = torch.as_tensor(((y_raw - y_mean) / y_std).T, dtype=torch.float64)
    m = min(inducing, MAX_INDUCING, len(idx))
    z = x[torch.linspace(0, len(idx) - 1, m).long()].unsqueeze(0).repeat(len(targets), 1, 1)
    module = BatchSGPR(len(targets), z).double()
    module.kernel.base_kernel.lengthscale = torch.ones_like(module.kernel.base_kernel.lengthscale)
    module.likelihood.noise = torch.full_like(module.likelihood.noise, 0.1)
    optimizer = torch.optim.Adam(module.parameters(), lr=0.1)
    with _single_thread():
        for _ in range(iterations):
            optimizer.zero_grad()
            loss = -module.bound(x, y).sum()
            loss.backward()
            optimizer.step()
        alpha, var_matrix = module.posterior(x, y)
    header: dict[str, Any] = {
        "format": FORMAT, "features": list(FEATURES), "targets": list(targets),
        "feature_mean": x_mean.tolist(), "feature_std": x_std.tolist(),
        "target_mean": y_mean.tolist(), "target_std": y_std.tolist(), "inducing_points": m,
        "kernel": "SGPR (Titsias bound), ScaleKernel(RBFKernel(ARD)), ConstantMean, GaussianLikelihood",
        "frame": "body", "units": {"fx": "N", "fy": "N", "fz": "N", "tx": "N m", "ty": "N m", "tz": "N m"},
        "vehicle": residual.vehicle.name, **(provenance or {}), "hyperparameters": _hyper(module, targets),
    }
    gp = ResidualGP(header, module, alpha, var_matrix)
    held = np.flatnonzero(residual.held)
    mean, _ = gp.predict(features(residual, held))
    after = remaining[held].copy()
    after[:, cols] -= mean
    header["training"] = {"points": len(idx), "iterations": iterations,
                          "heldout_rmse_before": rms(remaining[held]), "heldout_rmse_after": rms(after)}
    return gp


def load_residual_gp(json_path: str | Path) -> ResidualGP:
    """Rebuild a saved residual GP from its JSON header and weights file."""
    path = Path(json_path)
    try:
        header = json.loads(path.read_text())
        weights = path.parent / header["weights"]
        data = torch.load(weights, weights_only=True)
    except FileNotFoundError as exc:
        raise ConfigError(f"file not found ({exc.filename})", path=path) from None
    except (OSError, ValueError, KeyError, RuntimeError) as exc:
        raise ConfigError(f"not a residual-GP file ({type(exc).__name__}: {exc})", path=path) from None
    if header.get("format") != FORMAT:
        raise ConfigError(f"unknown format {header.get('format')!r} (expected {FORMAT!r})", path=path,
                          field="format")
    state = data["state_dict"]
    module = BatchSGPR(len(header["targets"]), torch.zeros_like(state["inducing"])).double()
    module.load_state_dict(state)
    return ResidualGP(header, module, data["alpha"], data["var_matrix"])
