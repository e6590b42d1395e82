"""The simulator itself (see the package docstring), batched: B flights of one vehicle step together."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

G0 = 9.80665
STATE = ("px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz")
FORMS = ("exp", "saturating", "inverse_square")


@dataclass(frozen=True)
class Effect:
    """One hidden effect: ``kind`` in ground, ceiling, wall, rotor_loss, com_offset, drag, mass; its numbers.

    Proximity gains (thrust × (1 + gain)) by ``form``: ``exp`` A e^(−d/L); ``saturating`` A / (1 + (d/L)⁴)
    (flat near the surface); ``inverse_square`` A·x/(1 − x), x = (R/4d)², d ≥ 0.6 R (Cheeseman–Bennett image
    rotor). d is each hub's own distance. A wall pulls every hub towards it by ``pull`` · γ_i e^(−d/L) and
    may cut its thrust by ``thrust_loss`` e^(−d/L), and tilt each rotor towards it by a hub moment ``moment`` (m)
    · γ_i e^(−d/L) about n × a_i (the disc's in-plane flapping under asymmetric inflow, as in forward flight).
    """

    kind: str
    params: dict[str, Any] = field(default_factory=dict)


#: Further kinds (their params): ``force_offset`` {"offsets": {rotor (1-based): N}}, a constant force added to
#: that rotor's thrust; ``payload`` {"mass", "length"}, a point mass on a rigid massless rod hinged at the true
#: centre of mass, swinging freely (2-DOF); ``quadratic_drag`` {"coefficient" (N s²/m²), "wind"}, world-frame
#: −c |v − w| (v − w) on the airframe; ``thrust_scale`` {"rate" (1/s), "step", "at"}: every rotor's thrust
#: × (1 − rate t) − step after ``at`` s (a battery's sag, a sudden loss).


@dataclass(frozen=True)
class Flight:
    """What to fly: one sine per axis (centre, amplitude, period s, phase) and a yaw sine."""

    center: tuple[float, float, float]
    amplitude: tuple[float, float, float]
    period: tuple[float, float, float] = (9.0, 11.0, 4.0)
    phase: tuple[float, float, float] = (0.0, 1.0, 0.0)
    yaw_amplitude: float = 0.6
    yaw_period: float = 13.0
    seed: int = 3


@dataclass
class _Geometry:
    mass: float
    J: np.ndarray
    radius: float
    k_tau: float
    tau: float
    limits: tuple[float, float]
    r: np.ndarray  # (n, 3) hub positions, declared origin
    a: np.ndarray  # (n, 3) unit thrust axes
    s: np.ndarray  # (n,) spins

    @classmethod
    def load(cls, path: Path) -> _Geometry:
        d = tomllib.loads(Path(path).read_text())
        rotors = d["rotors"]
        return cls(float(d["mass"]), np.diag(d["inertia"]), float(d["rotor_radius"]), float(d["torque_coefficient"]),
                   float(d["rotor_time_constant"]), (float(d["force_limits"][0]), float(d["force_limits"][1])),
                   np.array([r["position"] for r in rotors], float), np.array([r["axis"] for r in rotors], float),
                   np.array([r["spin"] for r in rotors], float))

    @property
    def G(self) -> np.ndarray:  # noqa: N802 - the allocation matrix is G in the literature
        """(6, n) body wrench about the declared origin per newton of rotor force."""
        torque = _cross(self.r, self.a) - (self.s * self.k_tau)[:, None] * self.a
        return np.vstack([self.a.T, torque.T])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b along the last axis (np.cross costs more than the whole right-hand side otherwise)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _rot(q: np.ndarray) -> np.ndarray:
    """(B, 3, 3) body -> world of (B, 4) quaternions w, x, y, z."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1)], axis=1)


def _mv(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("bij,bj->bi", M, v)


def _mtv(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("bji,bj->bi", M, v)


class _Laws:
    """Per-flight amplitudes / lengths of the three proximity forms for one surface kind."""

    def __init__(self, effects: list[dict[str, dict[str, Any]]], kind: str, radius: float) -> None:
        self.amp = np.zeros((len(effects), len(FORMS)))
        self.length = np.ones((len(effects), len(FORMS)))
        self.where = np.zeros(len(effects))
        self.radius = radius
        for b, eff in enumerate(effects):
            if kind in eff:
                e = eff[kind]
                j = FORMS.index(e.get("form", "exp"))
                self.amp[b, j] = e.get("amplitude", 1.0)
                self.length[b, j] = e.get("length", radius)
                self.where[b] = e.get("z", 0.0)

    def gain(self, d: np.ndarray) -> np.ndarray:
        """(B, n) thrust gain − 1 at per-hub distances d (B, n)."""
        d = np.maximum(d, 1e-3)
        a, L = self.amp[:, :, None], self.length[:, :, None]
        x = (self.radius / (4.0 * np.maximum(d, 0.6 * self.radius))) ** 2
        return np.asarray(a[:, 0] * np.exp(-d / L[:, 0]) + a[:, 1] / (1.0 + (d / L[:, 1]) ** 4)
                          + a[:, 2] * x / (1.0 - x))


class _Plant:
    """True dynamics of B flights: state [p_c, q, v_c, ω, γ] of the true centre of mass; effects of its own."""

    def __init__(self, geo: _Geometry, effects: list[list[Effect]]) -> None:
        self.geo = geo
        eff = [{e.kind: e.params for e in case} for case in effects]
        B, n = len(eff), len(geo.s)
        self.n = n
        self.mass = np.array([e.get("mass", {}).get("mass", geo.mass) for e in eff], float)
        self.c = np.array([e.get("com_offset", {}).get("offset", (0.0, 0.0, 0.0)) for e in eff], float)
        self.eta = np.ones((B, n))
        for b, e in enumerate(eff):
            if "rotor_loss" in e:
                self.eta[b, e["rotor_loss"]["rotor"] - 1] = e["rotor_loss"]["efficiency"]
        self.ground = _Laws(eff, "ground", geo.radius)
        self.ceiling = _Laws(eff, "ceiling", geo.radius)
        wall = [e.get("wall", {}) for e in eff]
        self.wall_point = np.array([w.get("point", (1e6, 0.0, 0.0)) for w in wall], float)
        self.wall_normal = np.array([w.get("normal", (-1.0, 0.0, 0.0)) for w in wall], float)
        self.wall_pull = np.array([w.get("pull", 0.0) for w in wall], float)
        self.wall_loss = np.array([w.get("thrust_loss", 0.0) for w in wall], float)
        self.wall_length = np.array([w.get("length", 1.0) for w in wall], float)
        self.wall_moment = np.array([w.get("moment", 0.0) for w in wall], float)
        drag = [e.get("drag", {}) for e in eff]
        self.drag = np.array([d.get("coefficient", (0.0, 0.0, 0.0)) for d in drag], float)
        self.wind = np.array([d.get("wind", (0.0, 0.0, 0.0)) for d in drag], float)
        self.hover_sum = geo.mass * G0 / max(float(geo.a[:, 2].mean()), 0.5)
        self.Jinv = np.linalg.inv(geo.J)
        self.offset = np.zeros((B, n))
        for b, e in enumerate(eff):
            for rotor, value in e.get("force_offset", {}).get("offsets", {}).items():
                self.offset[b, rotor - 1] = value
        quad = [e.get("quadratic_drag", {}) for e in eff]
        self.quad_drag = np.array([d.get("coefficient", 0.0) for d in quad], float)
        self.quad_wind = np.array([d.get("wind", (0.0, 0.0, 0.0)) for d in quad], float)
        scale = [e.get("thrust_scale", {}) for e in eff]
        self.sag = np.array([d.get("rate", 0.0) for d in scale], float)
        self.step = np.array([d.get("step", 0.0) for d in scale], float)
        self.step_at = np.array([d.get("at", 1e9) for d in scale], float)
        load = [e.get("payload", {}) for e in eff]
        self.load_mass = np.array([d.get("mass", 0.0) for d in load], float)
        self.load_length = np.array([d.get("length", 1.0) for d in load], float)
        self.t = 0.0

    def thrust_factor(self) -> np.ndarray:
        return np.asarray(1.0 - self.sag * self.t - self.step * (self.t >= self.step_at))

    def tension(self, x: np.ndarray, force_w: np.ndarray, wdot0: np.ndarray) -> np.ndarray:
        """(B, 3) world force the payload's rod pulls the vehicle with: the rod's constraint
        u·(a_load − a_hinge) + |v_load − v_hinge|²/L = 0 solved for the tension (hinge at the centre of mass, so
        no moment: ω̇ does not depend on it)."""
        d = x[:, 13 + self.n : 16 + self.n] - x[:, 0:3]
        length = np.maximum(np.linalg.norm(d, axis=1), 1e-9)
        u = d / length[:, None]
        rel = x[:, 16 + self.n : 19 + self.n] - x[:, 7:10]
        m = self.mass
        with np.errstate(divide="ignore"):
            inv_load = np.where(self.load_mass > 0, 1.0 / np.maximum(self.load_mass, 1e-12), 0.0)
        T = (np.einsum("bi,bi->b", rel, rel) / length - np.einsum("bi,bi->b", u, force_w) / m) / (inv_load + 1.0 / m)
        T = np.where(self.load_mass > 0, T, 0.0)
        return np.asarray(T[:, None] * u)

    def deriv(self, x: np.ndarray, f_cmd: np.ndarray) -> np.ndarray:
        g = self.geo
        q, v, w, gamma = x[:, 3:7], x[:, 7:10], x[:, 10:13], x[:, 13 : 13 + self.n]
        R = _rot(q)
        arm = g.r[None, :, :] - self.c[:, None, :]  # (B, n, 3) hubs from the true CoM, body
        hubs = x[:, None, 0:3] + np.einsum("bij,bkj->bki", R, arm)  # world
        d_wall = np.einsum("bki,bi->bk", hubs - self.wall_point[:, None, :], self.wall_normal)
        near_wall = np.exp(-np.maximum(d_wall, 1e-3) / self.wall_length[:, None])
        gain = (self.ground.gain(hubs[:, :, 2] - self.ground.where[:, None])
                + self.ceiling.gain(self.ceiling.where[:, None] - hubs[:, :, 2]) - self.wall_loss[:, None] * near_wall)
        made = self.eta * gamma * self.thrust_factor()[:, None]
        thrust = made * (1.0 + gain) + self.offset
        rotor_f = thrust[:, :, None] * g.a[None]  # (B, n, 3) body
        pull_w = -(self.wall_pull[:, None] * gamma * near_wall)[:, :, None] * self.wall_normal[:, None, :]
        pull_b = np.einsum("bji,bkj->bki", R, pull_w)
        hub_f = rotor_f + pull_b
        force_b = hub_f.sum(axis=1)
        torque_b = _cross(arm, hub_f).sum(axis=1) - np.einsum("k,bk,ki->bi", g.s * g.k_tau, made + self.offset, g.a)
        # hub moment tilting each disc towards the wall: about n × a_i, body frame (R^T n) × a_i
        tilt = _cross(np.broadcast_to(_mtv(R, self.wall_normal)[:, None, :], hub_f.shape), g.a[None])
        torque_b = torque_b + np.einsum("bk,bki->bi", self.wall_moment[:, None] * gamma * near_wall, tilt)
        scale = np.sqrt(np.maximum(gamma.sum(axis=1), 0.0) / self.hover_sum)
        rel = _mtv(R, v - self.wind)
        force_b = force_b - self.drag * rel * np.stack([scale, scale, np.ones_like(scale)], axis=1)
        air = v - self.quad_wind
        force_w = _mv(R, force_b) - (self.quad_drag * np.linalg.norm(air, axis=1))[:, None] * air
        wdot = (torque_b - _cross(w, w @ g.J.T)) @ self.Jinv.T
        pull = self.tension(x, force_w, wdot)
        acc = (force_w + pull) / self.mass[:, None] - np.array([0.0, 0.0, G0])
        load_acc = -pull * np.where(self.load_mass > 0, 1.0 / np.maximum(self.load_mass, 1e-12), 0.0)[:, None]
        load = np.concatenate([x[:, 16 + self.n : 19 + self.n], load_acc - np.array([0.0, 0.0, G0])], axis=1)
        qw, qx, qy, qz = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
        ox, oy, oz = w[:, 0], w[:, 1], w[:, 2]
        qdot = 0.5 * np.stack([-qx * ox - qy * oy - qz * oz, qw * ox + qy * oz - qz * oy,
                               qw * oy - qx * oz + qz * ox, qw * oz + qx * oy - qy * ox], axis=1)
        gdot = (np.clip(f_cmd, *g.limits) - gamma) / g.tau
        return np.concatenate([v, qdot, acc, wdot, gdot, load], axis=1)

    def project(self, x: np.ndarray) -> None:
        """Back onto the rod's constraint after a step (length L, no radial relative velocity)."""
        n = self.n
        d = x[:, 13 + n : 16 + n] - x[:, 0:3]
        u = d / np.maximum(np.linalg.norm(d, axis=1), 1e-9)[:, None]
        x[:, 13 + n : 16 + n] = x[:, 0:3] + self.load_length[:, None] * u
        rel = x[:, 16 + n : 19 + n] - x[:, 7:10]
        x[:, 16 + n : 19 + n] -= np.einsum("bi,bi->b", rel, u)[:, None] * u


class _Controller:
    """Cascaded PD(+I) on the declared vehicle: position -> thrust vector -> attitude (geometric) -> G⁺."""

    def __init__(self, geo: _Geometry, h: float, batch: int) -> None:
        self.geo, self.h = geo, h
        self.Ginv = np.linalg.pinv(geo.G)
        self.integral = np.zeros((batch, 3))
        self.az = max(float(geo.a[:, 2].mean()), 0.5)

    def __call__(self, meas: np.ndarray, ref: tuple[np.ndarray, ...]) -> np.ndarray:
        g = self.geo
        p, q, v, w = meas[:, 0:3], meas[:, 3:7], meas[:, 7:10], meas[:, 10:13]
        p_ref, v_ref, a_ref, yaw = ref
        e = p_ref - p
        self.integral = np.clip(self.integral + e * self.h, -0.5, 0.5)
        F = g.mass * (a_ref + 6.0 * e + 4.0 * (v_ref - v) + 3.0 * self.integral + np.array([0.0, 0.0, G0]))
        R = _rot(q)
        b3 = F / np.linalg.norm(F, axis=1, keepdims=True)
        c1 = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
        b2 = _cross(b3, c1)
        b2 /= np.linalg.norm(b2, axis=1, keepdims=True)
        Rd = np.stack([_cross(b2, b3), b2, b3], axis=2)
        E = 0.5 * (np.einsum("bji,bjk->bik", Rd, R) - np.einsum("bji,bjk->bik", R, Rd))
        e_r = np.stack([E[:, 2, 1], E[:, 0, 2], E[:, 1, 0]], axis=1)
        wn = 18.0
        torque = (-wn * wn * e_r - 1.6 * wn * w) @ g.J.T + _cross(w, w @ g.J.T)
        fz = np.einsum("bi,bi->b", F, R[:, :, 2])
        wrench = np.concatenate([np.zeros((len(F), 2)), fz[:, None], torque], axis=1)
        return np.asarray(np.clip(wrench @ self.Ginv.T, *g.limits))


def _reference(flights: list[Flight], t: float) -> tuple[np.ndarray, ...]:
    c = np.array([f.center for f in flights])
    a = np.array([f.amplitude for f in flights])
    om = 2 * math.pi / np.array([f.period for f in flights])
    ph = np.array([f.phase for f in flights])
    s = np.sin(om * t + ph)
    yaw = np.array([f.yaw_amplitude * math.sin(2 * math.pi * t / f.yaw_period) for f in flights])
    return c + a * s, a * om * np.cos(om * t + ph), -a * om * om * s, yaw


def simulate(vehicle_file: str | Path, cases: list[tuple[list[Effect], Flight]], duration: float = 40.0,
             rate: float = 100.0, substeps: int = 2, noise: bool = True) -> list[pd.DataFrame]:
    """Fly every (hidden effects, flight) case for ``duration`` s; one log DataFrame per case (module docstring)."""
    geo = _Geometry.load(Path(vehicle_file))
    flights = [f for _, f in cases]
    plant = _Plant(geo, [e for e, _ in cases])
    B, n, h = len(cases), len(geo.s), 1.0 / rate
    ctrl = _Controller(geo, h, B)
    rngs = [np.random.default_rng(f.seed) for f in flights]
    x = np.zeros((B, 19 + n))
    x[:, 0:3] = _reference(flights, 0.0)[0]
    x[:, 3] = 1.0
    x[:, 13 : 13 + n] = plant.hover_sum / n
    x[:, 13 + n : 16 + n] = x[:, 0:3] - plant.load_length[:, None] * np.array([0.0, 0.0, 1.0])
    steps = round(duration * rate)
    rows = np.zeros((B, steps, 1 + 13 + n + 6))
    sig = np.array([2e-4] * 3 + [1e-4] * 4 + [2e-3] * 3 + [2e-3] * 3) if noise else np.zeros(13)
    G, J, dt = geo.G, geo.J, h / substeps
    for k in range(steps):
        plant.t = k * h
        xdot = plant.deriv(x, x[:, 13 : 13 + n])  # the accelerations do not depend on the command (rotor lag)
        R, w, wdot, c = _rot(x[:, 3:7]), x[:, 10:13], xdot[:, 10:13], plant.c
        p = x[:, 0:3] - _mv(R, c)  # the declared origin, from the true centre of mass
        v = x[:, 7:10] - _mv(R, _cross(w, c))
        a = xdot[:, 7:10] - _mv(R, _cross(wdot, c) + _cross(w, _cross(w, c)))
        meas = np.concatenate([p, x[:, 3:7], v, w], axis=1)
        meas += sig * np.stack([r.standard_normal(13) for r in rngs])
        meas[:, 3:7] /= np.linalg.norm(meas[:, 3:7], axis=1, keepdims=True)
        f = ctrl(meas, _reference(flights, k * h))
        model = x[:, 13 : 13 + n] @ G.T
        truth_f = geo.mass * _mtv(R, a + np.array([0.0, 0.0, G0])) - model[:, 0:3]
        truth_t = wdot @ J.T + _cross(w, w @ J.T) - model[:, 3:6]
        rows[:, k] = np.concatenate([np.full((B, 1), k * h), meas, f, truth_f, truth_t], axis=1)
        for _ in range(substeps):
            k1 = plant.deriv(x, f)
            k2 = plant.deriv(x + 0.5 * dt * k1, f)
            k3 = plant.deriv(x + 0.5 * dt * k2, f)
            k4 = plant.deriv(x + dt * k3, f)
            x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            x[:, 3:7] /= np.linalg.norm(x[:, 3:7], axis=1, keepdims=True)
            plant.project(x)
    columns = ["t", *STATE, *(f"f{i}" for i in range(1, n + 1)),
               *(f"truth_{a}" for a in ("fx", "fy", "fz", "tx", "ty", "tz"))]
    return [pd.DataFrame(rows[b], columns=columns) for b in range(B)]
