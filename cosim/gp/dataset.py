"""GP training data from run logs (thesis §5.1.1, eq. 5.3): the nominal model's one-step residual.

For each tick j the NMPC state x_j = [p, η, ṗ, ω, γ] is rebuilt from the *measured* log (γ = the applied
commanded forces, u = γ̇ from their differences) and the nominal discrete model φ (the NMPC's own) predicts one
period ahead; the residual is the accelerations the nominal model lacks (what the GP-NMPC adds back),

    a_j = R_jᵀ (v_{j+1} − φ_v(x_j, u_j)) / h    ω̇_j = (ω_{j+1} − φ_ω(x_j, u_j)) / h

and a sample is its mean over a window of s periods (the stride), with the features at the window's middle:
one period's residual is mostly velocity noise / h, which the window mean divides by s. The translational
residual is in the body frame, because what a model lacks about rotors turns with the vehicle, so it stays
valid at another attitude than the data's (docs/gp_nmpc.md: why, measured). Feature sets: ``minimized``
(thesis) [p, u] → a_res; ``extended`` (thesis) [p, γ, u] → [a_res, ω̇_res]; ``position`` (default)
[p] → [a_res, ω̇_res]; or any set in a TOML file (:mod:`cosim.gp.feature_sets`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import pandas as pd

from cosim.config.errors import ConfigError
from cosim.config.vehicle import Vehicle
from cosim.gp.feature_sets import feature_set
from cosim.log import tick_table
from cosim.physics.prediction import continuous_model, discrete_model, quaternion_to_euler
from cosim.physics.rigid_body import euler_to_rotation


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
    t: np.ndarray  # (S,) time of each sample (its window's middle) in its run, s
    run: np.ndarray | None = None  # (S,) index of the run each sample comes from (None: one run)
    window_s: float = 0.0  # duration of a sample's window, s

    def decorrelated(self, spacing_s: float) -> np.ndarray:
        """Indices of a subset whose samples lie at least max(``spacing_s``, the window) apart in each run:
        windows that do not overlap, and residual noise (turbulence, correlated over ~0.2 s) nearly independent
        from one sample to the next — what the marginal likelihood's white-noise model assumes.
        ``spacing_s`` ≤ 0: every sample."""
        if spacing_s <= 0:
            return np.arange(len(self.t))
        gap = max(spacing_s, self.window_s)
        run = np.zeros(len(self.t), dtype=np.int64) if self.run is None else self.run
        picked: list[int] = []
        for r in np.unique(run):
            rows = np.flatnonzero(run == r)
            rows = rows[np.argsort(self.t[rows], kind="stable")]
            t = self.t[rows]
            i = 0
            while i < len(rows):  # greedy: the next sample at least a gap after the last one taken
                picked.append(int(rows[i]))
                i = int(np.searchsorted(t, t[i] + gap - 1e-9))
        return np.sort(np.asarray(picked, dtype=np.int64))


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


def _one_step_residuals(f: ca.Function, X: np.ndarray, U: np.ndarray, period: float) -> tuple[np.ndarray, ...]:
    """Per tick j: the body-frame translational and the angular acceleration residual of one period (eq. 5.3)."""
    n = U.shape[1]
    steps = len(X) - 1
    phi = discrete_model(f, period, substeps=1)
    pred = np.asarray(phi.map(steps)(X[:-1].T, U[:-1].T, ca.DM.zeros(n, steps))).T
    a_world = (X[1:, 6:9] - pred[:, 6:9]) / period
    R = np.asarray(_ROTATION.map(steps)(X[:-1, 3:6].T)).reshape(3, 3, steps, order="F")
    a_body = np.einsum("jik,kj->ki", R, a_world)  # R_jᵀ a_j
    return a_body, (X[1:, 9:12] - pred[:, 9:12]) / period


def _window_mean(r: np.ndarray, k: np.ndarray, s: int) -> np.ndarray:
    """Mean of rows [k, k + s) of ``r`` for every start k."""
    c = np.vstack([np.zeros((1, r.shape[1])), np.cumsum(r, axis=0)])
    return (c[k + s] - c[k]) / s


def build_dataset(runs: list[Path], vehicle: Vehicle, set_name: str = "position", stride: int = 5,
                  skip_s: float = 1.0, sets_file: Path | None = None) -> Dataset:
    """Residual samples from every run (each run's own period); the first ``skip_s`` of each is settling.
    ``set_name``: a built-in feature set or one defined in ``sets_file``."""
    n = vehicle.n_rotors
    set_features, set_targets = feature_set(set_name, sets_file)
    f = continuous_model(vehicle)
    feats_all, targs_all, t_all = [], [], []
    run_all: list[np.ndarray] = []
    window_s = 0.0
    feature_names, target_names = _expand(set_features, n), set_targets
    beyond = [f for f in feature_names if (m := re.fullmatch(r"(?:gamma|u)([0-9]+)", f)) and int(m[1]) > n]
    if beyond:
        raise ConfigError(f"feature(s) {beyond}: the vehicle {vehicle.name!r} has {n} rotors", path=sets_file)
    for run in runs:
        df = tick_table(run).to_pandas()
        period = float(np.median(np.diff(df["t"].to_numpy())))
        X, U = nmpc_states(df, n, period)
        if len(df) <= stride + 1:
            raise ValueError(f"{run}: {len(df)} ticks, fewer than the stride ({stride}) + 2")
        a_step, al_step = _one_step_residuals(f, X, U, period)
        # Window means over [k, k + s): cumulative sums, one subtraction per sample.
        k = np.arange(len(a_step) - stride + 1)
        k = k[df["t"].to_numpy()[k] >= skip_s]
        mid = k + stride // 2
        a_res, al_res = (_window_mean(r, k, stride) for r in (a_step, al_step))
        # u over the window: the mean rate, γ_k → γ_{k+s}.
        U_mean = (X[k + stride, 12:] - X[k, 12:]) / (stride * period)
        columns = {"px": X[mid, 0], "py": X[mid, 1], "pz": X[mid, 2], "vx": X[mid, 6], "vy": X[mid, 7],
                   "vz": X[mid, 8]}
        columns |= {f"gamma{i + 1}": X[mid, 12 + i] for i in range(n)}
        columns |= {f"u{i + 1}": U_mean[:, i] for i in range(n)}
        targets = {"ax": a_res[:, 0], "ay": a_res[:, 1], "az": a_res[:, 2],
                   "alx": al_res[:, 0], "aly": al_res[:, 1], "alz": al_res[:, 2]}
        feats_all.append(np.column_stack([columns[c] for c in feature_names]))
        targs_all.append(np.column_stack([targets[c] for c in target_names]))
        t_all.append(df["t"].to_numpy()[mid])
        run_all.append(np.full(len(mid), len(run_all)))
        window_s = max(window_s, stride * period)
    return Dataset(np.vstack(feats_all), np.vstack(targs_all), feature_names, target_names, np.concatenate(t_all),
                   np.concatenate(run_all), window_s)
