"""A small smooth flight in DESIGN.md columns, for round trips: every column moves, nothing is degenerate."""

from __future__ import annotations

import numpy as np
import pandas as pd


def sample_flight(seconds: float = 3.0, rate: float = 100.0, n_rotors: int = 4, seed: int = 0) -> pd.DataFrame:
    """A circle at 1 m with attitude wobble; distinct forces per rotor so that a renumbering shows."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * rate)) / rate
    w0 = 2.0 * np.pi / 3.0
    roll, pitch, yaw = 0.1 * np.sin(1.3 * t), 0.08 * np.cos(0.9 * t), 0.5 * np.sin(0.4 * t) + 0.3
    cr, sr, cp, sp, cy, sy = (np.cos(roll / 2), np.sin(roll / 2), np.cos(pitch / 2), np.sin(pitch / 2),
                              np.cos(yaw / 2), np.sin(yaw / 2))
    df = pd.DataFrame({
        "t": t,
        "px": 0.5 * np.cos(w0 * t), "py": 0.5 * np.sin(w0 * t), "pz": 1.0 + 0.1 * np.sin(t),
        "qw": cr * cp * cy + sr * sp * sy, "qx": sr * cp * cy - cr * sp * sy,
        "qy": cr * sp * cy + sr * cp * sy, "qz": cr * cp * sy - sr * sp * cy,
        "vx": -0.5 * w0 * np.sin(w0 * t), "vy": 0.5 * w0 * np.cos(w0 * t), "vz": 0.1 * np.cos(t),
        "wx": 0.13 * np.cos(1.3 * t), "wy": -0.072 * np.sin(0.9 * t), "wz": 0.2 * np.cos(0.4 * t),
    })
    for i in range(1, n_rotors + 1):
        df[f"f{i}"] = 0.08 + 0.01 * i + 0.005 * np.sin(2.0 * t + i) + 0.001 * rng.standard_normal(t.size)
    df["vbat"] = 4.1 - 0.05 * t / seconds
    df["ax"], df["ay"], df["az"] = 0.1 * np.sin(t), 0.2 * np.cos(t), 9.81 + 0.05 * np.sin(3 * t)
    df["tsx"], df["tsy"], df["tsz"] = 0.01 * np.sin(t), -0.02 * np.cos(t), 0.003 * np.sin(2 * t)
    df["landed"] = (t < 0.5).astype(float)
    return df
