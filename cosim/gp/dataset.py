"""GP training data from run logs (thesis §5.1.1, eq. 5.3): the nominal model's one-step residual.

For each sample k the NMPC state x_k = [p, η, ṗ, ω, γ] is rebuilt from the *measured* log (γ = the applied
commanded forces, u = γ̇ from their differences) and the nominal discrete model φ (the NMPC's own, from the
physics source) predicts x_{k+s} over a stride of s control periods. The residual is expressed as the
accelerations the nominal model lacks, which is what the GP-NMPC adds back:

    a_res = R_kᵀ (v_{k+s} − φ_v(x_k, u_k)) / (s h)    ω̇_res = (ω_{k+s} − φ_ω(x_k, u_k)) / (s h)

The translational residual is expressed in the body frame: what a model lacks about rotors (offsets, losses,
proximity gains along the thrust axes) turns with the vehicle, so a body-frame residual stays valid when the
GP-NMPC flies at another attitude than the data was collected at (a world-frame one left a ~1 cm offset).

A stride of a few periods (default 5 = 20 ms, the NMPC's shooting interval) keeps the sensor noise, divided by
s h, below the effects of interest. Feature sets:

- ``minimized`` (thesis): [p, u] → a_res           - ``extended`` (thesis): [p, γ, u] → [a_res, ω̇_res]
- ``position`` (default): [p] → [a_res, ω̇_res] — proximity effects depend on where the vehicle is.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import pandas as pd

from controllers.nmpc.model import continuous_model, discrete_model, quaternion_to_euler
from cosim.config.vehicle import Vehicle
from cosim.master.recorder import load_ticks
from cosim.physics.rigid_body import euler_to_rotation

FEATURE_SETS: dict[str, tuple[list[str], list[str]]] = {
    "position": (["px", "py", "pz"], ["ax", "ay", "az", "alx", "aly", "alz"]),
    "minimized": (["px", "py", "pz", "u*"], ["ax", "ay", "az"]),
    "extended": (["px", "py", "pz", "gamma*", "u*"], ["ax", "ay", "az", "alx", "aly", "alz"]),
}


def _rotation_function() -> ca.Function:
    eta = ca.SX.sym("eta", 3)
    return ca.Function("R", [eta], [ca.vec(euler_to_rotation(eta))])


_ROTATION = _rotation_function()


@dataclass
class Dataset:
    features: np.ndarray  # (S, d)
    targets: np.ndarray  # (S, o)
    feature_names: list[str]
    target_names: list[str]
    t: np.ndarray


def _expand(names: list[str], n: int) -> list[str]:
    out: list[str] = []
    for name in names:
        out += [f"{name[:-1]}{i}" for i in range(1, n + 1)] if name.endswith("*") else [name]
    return out


def nmpc_states(df: pd.DataFrame, n: int, period: float) -> tuple[np.ndarray, np.ndarray]:
    """(X (S, 12 + n), U (S, n)) of the NMPC state rebuilt from a measured log."""
    q = df[["qw", "qx", "qy", "qz"]].to_numpy()
    eta = np.array([quaternion_to_euler(row) for row in q])
    gamma = df[[f"f{i}" for i in range(1, n + 1)]].to_numpy()
    X = np.hstack([df[["px", "py", "pz"]].to_numpy(), eta, df[["vx", "vy", "vz"]].to_numpy(),
                   df[["wx", "wy", "wz"]].to_numpy(), gamma])
    U = np.vstack([np.diff(gamma, axis=0) / period, np.zeros((1, n))])
    return X, U


def build_dataset(runs: list[Path], vehicle: Vehicle, feature_set: str = "position", stride: int = 5,
                  skip_s: float = 1.0) -> Dataset:
    """Residual samples from every run (each run's own period); the first ``skip_s`` of each is settling."""
    if feature_set not in FEATURE_SETS:
        raise ValueError(f"unknown feature set {feature_set!r} (known: {', '.join(FEATURE_SETS)})")
    n = vehicle.n_rotors
    f = continuous_model(vehicle)
    feats_all, targs_all, t_all = [], [], []
    feature_names, target_names = (_expand(x, n) for x in FEATURE_SETS[feature_set])
    for run in runs:
        df = load_ticks(run)
        period = float(np.median(np.diff(df["t"].to_numpy())))
        phi = discrete_model(f, stride * period, substeps=stride)
        X, U = nmpc_states(df, n, period)
        k = np.arange(len(df) - stride)
        k = k[df["t"].to_numpy()[k] >= skip_s]
        # u held over the stride: the mean rate, so the model integrates γ from γ_k to γ_{k+s} exactly.
        U_mean = (X[k + stride, 12:] - X[k, 12:]) / (stride * period)
        pred = np.asarray(phi.map(len(k))(X[k].T, U_mean.T, ca.DM.zeros(n, len(k)))).T
        dt = stride * period
        a_world = (X[k + stride, 6:9] - pred[:, 6:9]) / dt
        R = np.asarray(_ROTATION.map(len(k))(X[k, 3:6].T)).reshape(3, 3, len(k), order="F")
        a_res = np.einsum("jik,kj->ki", R, a_world)  # R_kᵀ a_k
        al_res = (X[k + stride, 9:12] - pred[:, 9:12]) / dt
        columns = {"px": X[k, 0], "py": X[k, 1], "pz": X[k, 2]}
        columns |= {f"gamma{i + 1}": X[k, 12 + i] for i in range(n)} | {f"u{i + 1}": U[k, i] for i in range(n)}
        targets = {"ax": a_res[:, 0], "ay": a_res[:, 1], "az": a_res[:, 2],
                   "alx": al_res[:, 0], "aly": al_res[:, 1], "alz": al_res[:, 2]}
        feats_all.append(np.column_stack([columns[c] for c in feature_names]))
        targs_all.append(np.column_stack([targets[c] for c in target_names]))
        t_all.append(df["t"].to_numpy()[k])
    return Dataset(np.vstack(feats_all), np.vstack(targs_all), feature_names, target_names, np.concatenate(t_all))
