"""A sparse GP residual model: per output its SGPR posterior, and the posterior mean and variance as CasADi
expressions for the GP-NMPC (all outputs evaluated together, thesis §5.1.2 evaluated them serially).

SGPR (Titsias 2009) with M inducing points Z: the posterior mean is k(s, Z) α + c with
α = σ⁻² Σ K_ZX y, Σ = (K_ZZ + σ⁻² K_ZX K_XZ)⁻¹, and the variance k(s,s) − k(s,Z)(K_ZZ⁻¹ − Σ) k(Z,s) + σ². Both
are plain expressions in s, so the NMPC's Jacobians include the GP (thesis eq. 5.10), and the cost of the
model inside the NMPC depends on M, not on the number of training samples.

Trained by :mod:`cosim.gp.train`, stored by :mod:`cosim.gp.model_file` (no pickle).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

#: The model file's ``format`` and schema version (:mod:`cosim.gp.model_file`).
FORMAT = "cosim-gp"
SCHEMA = 2


@dataclass
class OutputGP:
    """One output's trained posterior, in numpy (float64)."""

    name: str
    Z: np.ndarray  # (M, d) inducing inputs
    alpha: np.ndarray  # (M,)
    lengthscale: np.ndarray  # (d,)
    outputscale: float
    noise: float
    mean: float
    var_matrix: np.ndarray  # (M, M) = K_ZZ⁻¹ − Σ
    used: bool = True  # False: held-out RMSE not improved, left out of the NMPC (its cost, none of its noise)


@dataclass
class GPModel:
    header: dict[str, Any]
    outputs: list[OutputGP]
    x_mean: np.ndarray  # feature normalisation
    x_std: np.ndarray
    y_std: np.ndarray  # target scales (each output trained on y / y_std)

    @property
    def feature_names(self) -> list[str]:
        return list(self.header["features"])

    @property
    def target_names(self) -> list[str]:
        return list(self.header["targets"])

    def casadi_mean_and_var(self, s: ca.SX) -> tuple[ca.SX, ca.SX]:
        """(posterior means, variances) of every output at features ``s`` (physical units)."""
        sn = (s - ca.DM(self.x_mean)) / ca.DM(self.x_std)
        means, variances = [], []
        for k, out in enumerate(self.outputs):
            if not out.used:
                means.append(ca.SX(0))
                variances.append(ca.SX(0))
                continue
            diff = (ca.repmat(sn.T, out.Z.shape[0], 1) - ca.DM(out.Z)) / ca.repmat(ca.DM(out.lengthscale).T,
                                                                                    out.Z.shape[0], 1)
            kvec = out.outputscale * ca.exp(-0.5 * ca.sum2(diff**2))
            means.append((ca.dot(kvec, ca.DM(out.alpha)) + out.mean) * self.y_std[k])
            var = out.outputscale - ca.dot(kvec, ca.mtimes(ca.DM(out.var_matrix), kvec)) + out.noise
            variances.append(ca.fmax(var, 0.0) * self.y_std[k] ** 2)
        return ca.vertcat(*means), ca.vertcat(*variances)

    def casadi_latent_ratio(self, s: ca.SX) -> ca.SX:
        """Per output, the latent (noise-free) posterior variance over the prior variance at ``s``: ≈ 0 where the
        GP has data, → 1 where it has none (0 for unused outputs). Scale-free, unlike the predictive variance,
        whose noise term dominates near the data when the targets are noisy."""
        sn = (s - ca.DM(self.x_mean)) / ca.DM(self.x_std)
        ratios = []
        for out in self.outputs:
            if not out.used:
                ratios.append(ca.SX(0))
                continue
            diff = (ca.repmat(sn.T, out.Z.shape[0], 1) - ca.DM(out.Z)) / ca.repmat(ca.DM(out.lengthscale).T,
                                                                                    out.Z.shape[0], 1)
            kvec = out.outputscale * ca.exp(-0.5 * ca.sum2(diff**2))
            latent = out.outputscale - ca.dot(kvec, ca.mtimes(ca.DM(out.var_matrix), kvec))
            ratios.append(ca.fmin(ca.fmax(latent / out.outputscale, 0.0), 1.0))
        return ca.vertcat(*ratios)

    def numeric_latent_ratio(self) -> ca.Function:
        s = ca.SX.sym("s", len(self.feature_names))
        return ca.Function("gp_ratio", [s], [self.casadi_latent_ratio(s)], {"cse": True})

    def numeric_mean(self) -> ca.Function:
        """The posterior means alone: without the variance's M × M products per output it costs ~1/20 (a
        6-output, 200-point GP here: 56 µs against 1.28 ms for mean and variance)."""
        s = ca.SX.sym("s", len(self.feature_names))
        mean, _ = self.casadi_mean_and_var(s)
        return ca.Function("gp_mean", [s], [mean], {"cse": True})

    def numeric(self) -> ca.Function:
        s = ca.SX.sym("s", len(self.feature_names))
        mean, var = self.casadi_mean_and_var(s)
        return ca.Function("gp", [s], [mean, var], {"cse": True})
