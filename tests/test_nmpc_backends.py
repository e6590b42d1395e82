"""The direct HPIPM backend (hpipm_rti.c) solves the same QP as CasADi's conic hpipm plugin.

Both are given the same packed inputs along a closed loop with a reference step and a tight rate bound, so the
γ̇ boxes are active on part of the horizon; both solve to a tight tolerance from a cold start. The direct layout
is the conic one without the trailing dual warm-start fields, so the same z serves both. (One difference is by
design: the direct step linearises stage 0 at the measured x0 rather than at the warm start's first node.)
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from controllers.nmpc.controller import NMPCController
from controllers.nmpc.hpipm_direct import DirectRti
from cosim.config.vehicle import Vehicle
from cosim.master.closed_loop import fly
from tests.master_helpers import scenario

TIGHT = {"hpipm_mode": "balance", "qp_tol": 1e-9, "qp_max_iter": 100, "force_rate_limit": 20.0, "output": "states"}


def test_direct_backend_solves_the_same_qp_as_the_conic_plugin(fmu_path, fiberthex: Vehicle) -> None:  # type: ignore[no-untyped-def]
    period = 0.004
    conic = NMPCController(fiberthex, period, {**TIGHT, "qp_backend": "casadi_conic"})
    direct = NMPCController(fiberthex, period, {**TIGHT, "qp_backend": "hpipm_direct", "qp_warm_start": 0})
    assert isinstance(direct.rti, DirectRti) and not isinstance(conic.rti, DirectRti)
    n_direct = direct.layout.n_in
    sc, so, dsl = conic.s_out, direct.s_out, direct.s_out
    diffs: list[float] = []
    saturated = 0
    conic_rti = conic.rti

    def both(z: np.ndarray) -> object:
        # The direct step linearises stage 0 at the measured x0, the conic one at the warm start's first node:
        # give both the same point so that they solve the same QP.
        z = z.copy()
        z[conic.s_in["X"].start : conic.s_in["X"].start + conic.dims.nx] = z[conic.s_in["x0"]]
        out_c = np.asarray(conic_rti(z)).ravel()
        out_d = direct.rti(np.ascontiguousarray(z[:n_direct]))
        assert out_d[dsl["stats"]][0] == 0  # HPIPM converged
        for name in ("X", "U"):
            a, b = out_c[sc[name]], out_d[so[name]]
            diffs.append(float(np.max(np.abs(a - b)) / (1.0 + np.max(np.abs(a)))))
        nonlocal saturated
        saturated += int(np.any(np.abs(np.abs(out_c[sc["U"]]) - 20.0) < 1e-6))
        return out_c

    conic.rti = both  # type: ignore[assignment]
    # The shared closed loop (the kernel, in-process), 150 ticks with a reference step at tick 20.
    step = {"at": 20 * period, "action": "set_reference", "reference": {"kind": "hover", "position": [0.3, -0.2, 1.4]}}
    flight = fly(scenario([{"name": "conic", "module": "controllers.nmpc", "active": True,
                            "params": {**TIGHT, "qp_backend": "casadi_conic"}}], duration=150 * period, effects={},
                          events=[step]), instances={"conic": conic})
    assert flight.manifest["status"] == "completed" and len(flight.ticks) == 150
    assert saturated > 10  # the rate bounds were active in many of the compared QPs
    # Two interior-point runs to μ ≤ 1e-9 agree to ~1e-9 (relative); a tick where a rate bound is just becoming
    # active amplifies the residual tolerance (measured worst 2.4e-5).
    assert float(np.median(diffs)) < 1e-7, np.median(diffs)
    assert max(diffs) < 1e-4, max(diffs)


class _InputDependentOutput(NMPCController):
    """The nominal NMPC tracking an output that also depends on u (as a GP residual with input features makes
    it): exercises the cross term S, the stage-0 and the terminal handling of the direct backend."""

    def output_model(self) -> ca.Function:
        base = super().output_model()
        x, u, d = ca.SX.sym("x", self.dims.nx), ca.SX.sym("u", self.dims.nu), ca.SX.sym("d", self.n_model_params)
        mix = ca.DM(np.random.default_rng(4).normal(size=(18, self.dims.nu)) * 0.05)
        return ca.Function("y", [x, u, d], [base(x, u, d) + mix @ ca.sin(u) + 0.01 * ca.sumsqr(u) * x[0]])


def _reference_qp(ctrl: NMPCController, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The same RTI QP written out independently: φ and y linearised at (X̄, Ū) (x̄_0 = x0), Gauss–Newton cost,
    all stages in one dense QP solved by qrqp (an active-set method: exact at the solution)."""
    s, nx, nu, N = ctrl.s_in, ctrl.dims.nx, ctrl.dims.nu, ctrl.cfg.horizon
    ny = ctrl.layout.ny
    x0 = z[s["x0"]]
    X = z[s["X"]].reshape(N + 1, nx).T.copy()
    X[:, 0] = x0
    U = z[s["U"]].reshape(N, nu).T
    Yref = z[s["Yref"]].reshape(N + 1, ny).T
    q, qN, r, d, b = z[s["q"]], z[s["qN"]], z[s["r"]], z[s["d"]], z[s["bounds"]]
    xs, us, ds = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("d", len(d))
    phi, out = ctrl.prediction_model()(xs, us, ds), ctrl.output_model()(xs, us, ds)
    lin = ca.Function("lin", [xs, us, ds], [phi, ca.jacobian(phi, xs), ca.jacobian(phi, us), out,
                                            ca.jacobian(out, xs), ca.jacobian(out, us)])
    xv = [ca.MX(x0)] + [ca.MX.sym(f"x{k}", nx) for k in range(1, N + 1)]
    uv = [ca.MX.sym(f"u{k}", nu) for k in range(N)]
    cost, g = 0, []
    for k in range(N + 1):
        ubar = U[:, min(k, N - 1)]
        xn, A, B, y, C, D = (np.asarray(v) for v in lin(X[:, k], ubar, d))
        ylin = y.ravel() + C @ (xv[k] - X[:, k])
        if k < N:
            ylin = ylin + D @ (uv[k] - ubar)
            cost += 0.5 * ca.sumsqr(np.sqrt(r) * uv[k])
            g.append(xv[k + 1] - (xn.ravel() + A @ (xv[k] - X[:, k]) + B @ (uv[k] - ubar)))
        cost += 0.5 * ca.sumsqr(np.sqrt(qN if k == N else q) * (ylin - Yref[:, k]))
    w = ca.vertcat(*xv[1:], *uv)
    lbx = np.r_[np.tile(np.r_[np.full(12, -np.inf), np.full(nu, b[0])], N), np.full(nu * N, b[2])]
    ubx = np.r_[np.tile(np.r_[np.full(12, np.inf), np.full(nu, b[1])], N), np.full(nu * N, b[3])]
    solver = ca.qpsol("ref", "qrqp", {"x": w, "f": cost, "g": ca.vertcat(*g)},
                      {"print_iter": False, "print_header": False, "print_info": False})
    w_opt = np.asarray(solver(lbx=lbx, ubx=ubx, lbg=0, ubg=0)["x"]).ravel()
    X_opt = np.c_[x0, w_opt[: nx * N].reshape(N, nx).T]
    return X_opt, w_opt[nx * N :].reshape(N, nu).T


def test_direct_backend_matches_an_independent_qp_with_an_input_dependent_output(fiberthex: Vehicle) -> None:
    ctrl = _InputDependentOutput(fiberthex, 0.004, {"hpipm_mode": "balance", "qp_tol": 1e-10, "qp_max_iter": 100,
                                                    "qp_warm_start": 0, "horizon": 8, "force_rate_limit": 30.0})
    rng = np.random.default_rng(7)
    z, s = ctrl.z, ctrl.s_in
    nx, nu, N = ctrl.dims.nx, ctrl.dims.nu, ctrl.cfg.horizon
    hover = np.r_[np.zeros(12), ctrl.hover]
    x0 = hover + np.r_[rng.normal(size=12) * 0.05, rng.normal(size=nu) * 0.3]
    z[s["x0"]] = x0
    z[s["X"]] = (np.tile(hover, N + 1) + rng.normal(size=nx * (N + 1)) * 0.02)
    z[s["U"]] = rng.normal(size=nu * N) * 5.0
    yref = np.zeros((ctrl.layout.ny, N + 1))
    yref[0:3] = np.array([0.2, -0.1, 0.15])[:, None]  # a step: some γ̇ bounds become active
    z[s["Yref"]] = yref.ravel(order="F")
    assert isinstance(ctrl.rti, DirectRti)
    ctrl.rti.reset()
    out = np.asarray(ctrl.rti(z))
    assert out[ctrl.s_out["stats"]][0] == 0
    X_ref, U_ref = _reference_qp(ctrl, z)
    U = out[ctrl.s_out["U"]].reshape(N, nu).T
    X = out[ctrl.s_out["X"]].reshape(N + 1, nx).T
    assert np.any(np.isclose(np.abs(U_ref), 30.0, atol=1e-6))  # a rate bound is active
    np.testing.assert_allclose(U, U_ref, atol=1e-5 * (1 + np.abs(U_ref).max()))
    np.testing.assert_allclose(X, X_ref, atol=1e-6)
