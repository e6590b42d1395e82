"""Hand identify's residual GP (``cosim-residual-gp/1``: body force / torque in N, N m) to the GP-NMPC
(``cosim-gp/1``: body accelerations). The posterior is the same; only the units change — a = F / m per axis and
ω̇_i = τ_i / J_ii (a diagonal inertia keeps the outputs independent) — and identify's target mean is folded into
each output's constant.

Caveat for the user: identify's residual is what remains *after* the effects it identified; the GP-NMPC adds
the GP to the nominal rigid body. The hand-over is exact when identify found no effect (everything is in the
GP); otherwise the identified effects belong in the plant / model file and the GP covers the rest.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cosim.config.vehicle import Vehicle
from cosim.gp.model import FORMAT, GPModel, OutputGP, save_gp

_TARGETS = {"fx": "ax", "fy": "ay", "fz": "az", "tx": "alx", "ty": "aly", "tz": "alz"}


def from_residual_gp(gp: object, vehicle: Vehicle) -> GPModel:
    """A GP-NMPC model from an identify ``ResidualGP`` (see cosim.identify.gp)."""
    h = gp.header  # type: ignore[attr-defined]
    module = gp.module  # type: ignore[attr-defined]
    T = len(h["targets"])
    z = module.state_dict()["inducing"].detach().numpy()
    ls = module.kernel.base_kernel.lengthscale.detach().reshape(T, -1).numpy()
    sf2 = module.kernel.outputscale.detach().reshape(-1).numpy()
    noise = module._noise().detach().numpy()
    c = module.mean.constant.detach().reshape(-1).numpy()
    alpha = gp.alpha.detach().numpy()  # type: ignore[attr-defined]
    var = gp.var_matrix.detach().numpy()  # type: ignore[attr-defined]
    J = np.diag(vehicle.inertia_matrix)
    before = h.get("training", {}).get("heldout_rmse_before", {})
    after = h.get("training", {}).get("heldout_rmse_after", {})
    outputs, y_std = [], []
    for k, target in enumerate(h["targets"]):
        scale = vehicle.mass if target.startswith("f") else J["xyz".index(target[1])]
        std, mean = h["target_std"][k], h["target_mean"][k]
        used = target not in before or after.get(target, 0.0) < 0.95 * before[target]
        outputs.append(OutputGP(_TARGETS[target], z[k], alpha[k], ls[k], float(sf2[k]), float(noise[k]),
                                float(c[k] + mean / std), var[k], bool(used)))
        y_std.append(std / scale)
    header = {"format": FORMAT, "features": list(h["features"]), "targets": [_TARGETS[t] for t in h["targets"]],
              "inducing": int(h.get("inducing_points", z.shape[1])), "samples": h.get("training", {}).get("points"),
              "source": "cosim identify (residual after the identified effects)", "frame": "body",
              "rmse_before": before, "rmse_after": after}
    return GPModel(header, outputs, np.asarray(h["feature_mean"]), np.asarray(h["feature_std"]), np.asarray(y_std))


def export_for_gp_nmpc(gp: object, vehicle: Vehicle, path: Path, source_log: Path) -> Path:
    save_gp(from_residual_gp(gp, vehicle), path, vehicle, [source_log], "identify")
    return path
