"""Our side of the acados comparison, in .venv: the replay's inputs, the spec acados is built from, the model
values it is checked against, and our replay worker.

Why the replay is of RTI inputs rather than measurements: acados gets x0 and the references, not a
Measurement, so both sides are fed the same arrays — x0 = [p, η, ṗ, ω, γ] and y_ref over the horizon exactly as
NMPCController.step writes them into the packed z (captured from a controller stepping through the recorded
measurements; the shadow's γ is the applied force, so the inputs do not depend on any solver's answers).
``python -m benchmarks.acados.ours worker BUILD REPLAY OUT`` replays them through DirectRti as step() does.
"""

from __future__ import annotations

import os
import sys
import time
from typing import Any

import casadi as ca
import numpy as np

from benchmarks.acados.protocol import protocol_stream, serve
from benchmarks.nmpc_shadow import SCENARIO
from controllers.nmpc.controller import NMPCController
from controllers.nmpc.hpipm_direct import STATUS_NAN, DirectRti
from controllers.nmpc.rti import CFLAGS
from cosim import blasfeo
from cosim.scenario.loading import load_scenario
from cosim.sdk import Measurement


def controller(build: str) -> NMPCController:
    """The thesis scenario's nominal NMPC on ``build`` (ValueError if it got another one)."""
    sc = load_scenario(SCENARIO)
    previous = os.environ.get(blasfeo.ENV)
    os.environ[blasfeo.ENV] = build
    try:
        c = NMPCController(sc.vehicle_model, sc.timing.period, dict(sc.controllers[0].params))
    finally:
        os.environ.pop(blasfeo.ENV) if previous is None else os.environ.__setitem__(blasfeo.ENV, previous)
    if not isinstance(c.rti, DirectRti) or c.rti.blasfeo != build:
        raise ValueError(f"asked for the {build} build, got {getattr(c.rti, 'blasfeo', None)}")
    return c


def spec(c: NMPCController) -> dict[str, Any]:
    """What acados's OCP is built from: the vehicle and the controller's horizon, weights, bounds, HPIPM budget."""
    v, s = c.vehicle, c.s_in
    return {"vehicle": {"mass": v.mass, "torque_coefficient": v.torque_coefficient, "rotor_radius": v.rotor_radius,
                        "inertia": v.inertia_matrix.tolist(),
                        "rotors": [{"position": list(map(float, r.position)), "axis": list(map(float, r.axis)),
                                    "spin": float(r.spin)} for r in v.rotors]},
            "horizon": c.cfg.horizon, "dt": c.cfg.dt, "q": c.z[s["q"]].tolist(), "qN": c.z[s["qN"]].tolist(),
            "r": c.z[s["r"]].tolist(), "bounds": c.z[s["bounds"]].tolist(), "qp_tol": c.cfg.qp_tol,
            "qp_max_iter": c.cfg.qp_max_iter, "cflags": " ".join(f for f in CFLAGS if f not in ("-fPIC", "-shared"))}


class _Capturing(DirectRti):
    """DirectRti keeping a copy of every packed input it is called with."""

    seen: list[np.ndarray]

    def __call__(self, z: np.ndarray) -> np.ndarray:
        self.seen.append(z.copy())
        return super().__call__(z)


def replay_inputs(c: NMPCController, measurements: list[Measurement]) -> dict[str, np.ndarray]:
    """x0 (T × nx), yref (T × ny × N+1) and d (T × np) as c.step writes them into z before its RTI call."""
    assert isinstance(c.rti, DirectRti)
    original: type = type(c.rti)
    c.rti.__class__ = _Capturing
    assert isinstance(c.rti, _Capturing)
    c.rti.seen = []
    try:
        for m in measurements:
            c.step(m)
        zs = np.array(c.rti.seen)
    finally:
        c.rti.__class__ = original
    s, ny = c.s_in, c.layout.ny or c.dims.nx
    yref = zs[:, s["Yref"]].reshape(len(zs), c.cfg.horizon + 1, ny).transpose(0, 2, 1)
    return {"x0": zs[:, s["x0"]], "yref": yref, "d": zs[:, s["d"]]}


def model_values(c: NMPCController, n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Random points around hover (attitudes to ±0.5 rad, forces within the bounds) with our f, φ and
    ∂φ/∂[x, u] there, for acados's model to be checked against."""
    rng = np.random.default_rng(seed)
    nx, nu = c.dims.nx, c.dims.nu
    lo, hi = c.vehicle.force_limits
    x = np.c_[rng.uniform(-1, 1, (n, 3)), rng.uniform(-0.5, 0.5, (n, 3)), rng.uniform(-2, 2, (n, 3)),
              rng.uniform(-1, 1, (n, 3)), rng.uniform(lo, hi, (n, nx - 12))]
    u, d = rng.uniform(-100, 100, (n, nu)), rng.uniform(-3, 3, (n, c.n_model_params))
    f, phi = c.prediction().continuous(), c.prediction_model()
    xs, us, ds = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("d", c.n_model_params)
    jac = ca.Function("phi_jacobian", [xs, us, ds], [ca.jacobian(phi(xs, us, ds), ca.vertcat(xs, us))])
    ev = [[np.asarray(fn(x[i], u[i], d[i])) for fn in (f, phi, jac)] for i in range(n)]
    return {"x": x, "u": u, "d": d, "f": np.array([e[0].ravel() for e in ev]),
            "phi": np.array([e[1].ravel() for e in ev]), "jac": np.array([e[2] for e in ev])}


def run_worker(build: str, replay: str, out: str, answers: Any) -> None:
    """Serve the replay's ticks through our RTI call on ``build``; on ``stop`` write per-tick results."""
    data = np.load(replay)
    x0s, yrefs, ds = data["x0"], data["yref"], data["d"]
    c = controller(build)
    rti, z, si, so, nu = c.rti, c.z, c.s_in, c.s_out, c.dims.nu
    assert isinstance(rti, DirectRti)
    rows, u0 = np.zeros((len(x0s), 3)), np.zeros((len(x0s), nu))  # rti_ns, status, iterations

    def tick(k: int) -> None:
        z[si["x0"]] = x0s[k]
        if k == 0:
            z[si["X"]] = np.tile(x0s[k], c.cfg.horizon + 1)
        z[si["Yref"]] = yrefs[k].T.ravel()
        z[si["d"]] = ds[k]
        t0 = time.perf_counter_ns()
        result = rti(z)
        t1 = time.perf_counter_ns()
        stats = result[so["stats"]]
        rows[k] = (t1 - t0, stats[0], stats[1])
        if stats[0] >= STATUS_NAN or not np.isfinite(result[so["U"]]).all():
            rti.reset()
            return
        z[si["X"]], z[si["U"]] = result[so["X"]], result[so["U"]]
        u0[k] = result[so["U"]][:nu]

    serve(tick, answers)
    np.savez(out, rows=rows, u0=u0)


if __name__ == "__main__":
    if len(sys.argv) != 5 or sys.argv[1] != "worker":
        print("usage: python -m benchmarks.acados.ours worker BUILD REPLAY OUT", file=sys.stderr)
        sys.exit(2)
    if sys.argv[2] not in ("avx2", "generic"):
        print(f"acados ours: BUILD {sys.argv[2]!r} is not avx2 or generic", file=sys.stderr)
        sys.exit(2)
    run_worker(sys.argv[2], sys.argv[3], sys.argv[4], protocol_stream())
