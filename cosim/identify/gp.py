"""What is left: a sparse GP of the residual that no identified effect explains.

The same pipeline as ``cosim train-gp``: the residual becomes a :class:`~cosim.gp.dataset.Dataset`, the one
trainer (:func:`cosim.gp.train.train_gp`) fits it and the one model file (:mod:`cosim.gp.model_file`) stores
it, so the GP-NMPC flies identify's GP as it is. Features: world position (m) and velocity (m/s) ``px … vz``;
targets: the body-frame residual force and torque after the identified effects, as the accelerations the model
lacks (``ax ay az`` = F / m, ``alx aly alz`` = J⁻¹ τ) — what the GP-NMPC adds to its nominal rigid body. The
trainer's held-out part is identify's held-out part (the same time split), so the header's held-out RMSE is
measured on samples the effects were not fitted on either.

Caveat: the GP-NMPC adds the GP to the *nominal* rigid body; identify's residual is what remains after the
effects it identified. The hand-over is exact when identify found no effect; otherwise the identified effects
belong in the plant / model file and the GP covers the rest.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cosim.gp.dataset import Dataset
from cosim.gp.model import GPModel
from cosim.identify.residual import AXES, Residual

FEATURES = ("px", "py", "pz", "vx", "vy", "vz")
TARGETS = ("ax", "ay", "az", "alx", "aly", "alz")  # AXES fx … tz as accelerations (module doc)
MAX_INDUCING = 100


def residual_dataset(residual: Residual, remaining: np.ndarray, max_points: int) -> tuple[Dataset, int]:
    """The valid samples (fit and held-out, time order, strided to ≤ ``max_points``) as a GP dataset, and how
    many of them are held out."""
    idx = np.flatnonzero(residual.fit | residual.held)
    idx = idx[np.argsort(residual.samples.t[idx], kind="stable")]
    idx = idx[:: max(1, int(np.ceil(len(idx) / max_points)))]
    s, v = residual.samples, residual.vehicle
    wrench = remaining[idx][:, [AXES.index(a) for a in ("fx", "fy", "fz", "tx", "ty", "tz")]]
    targets = np.hstack([wrench[:, :3] / v.mass, wrench[:, 3:] @ np.linalg.inv(np.asarray(v.inertia_matrix)).T])
    data = Dataset(np.hstack([s.p[idx], s.v[idx]]), targets, list(FEATURES), list(TARGETS), s.t[idx])
    return data, int(residual.held[idx].sum())


def fit_residual_gp(residual: Residual, remaining: np.ndarray, *, iterations: int = 60, max_points: int = 600,
                    inducing: int = MAX_INDUCING, seed: int = 0,
                    provenance: dict[str, str] | None = None) -> tuple[GPModel, dict[str, Any]]:
    """Train on ``remaining`` (N, 6), the residual after the identified effects; (model, training report)."""
    from cosim.gp.train import train_gp

    data, held = residual_dataset(residual, remaining, max_points)
    model, report = train_gp(data, inducing=min(inducing, MAX_INDUCING), iters=iterations,
                             heldout_fraction=held / len(data.t), seed=seed)
    model.header.update({"source": "cosim identify (residual after the identified effects)", "frame": "body",
                         "units": {"ax": "m/s²", "ay": "m/s²", "az": "m/s²", "alx": "rad/s²", "aly": "rad/s²",
                                   "alz": "rad/s²"}, **(provenance or {})})
    return model, report
