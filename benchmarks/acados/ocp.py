"""The thesis OCP in acados, from the repository's own model code, run by build/acados-venv's python.

Why the model is rebuilt here: that environment's casadi (3.6.7) cannot read functions serialised by the
project's 3.8.2, so the same source is imported instead — cosim.physics.prediction (f) and
controllers.nmpc.output (the tracked output y of thesis eq. 4.19) need casadi and numpy only. The vehicle and
the NMPC's weights come from a JSON spec the driver writes (benchmarks/nmpc_acados.py).

The OCP: ERK4, one step per shooting interval, NONLINEAR_LS on [y(x, u, d), u] with W = diag(q, r) / dt
(acados scales stage costs by the interval), terminal y at weight qN, x0 fixed by its bounds, boxes on γ and γ̇;
``d`` (the per-rotor disturbance) is the parameter p. Settings ``matched``: SQP_RTI, HPIPM on the uncondensed QP
(cond_N = N), SPEED_ABS, 30 iterations, tolerances 1e-6, primal-dual warm start, square-root Riccati, the model
functions compiled with our flags — our RTI step's. ``defaults``: SQP_RTI, ERK4, the rest as acados sets them.

``python -m benchmarks.acados.ocp check SPEC POINTS OUT``: f, φ and ∂φ/∂(x, u) (acados's own integrator) at the
points; ``... worker SPEC VARIANT REPLAY OUT``: a replay worker (benchmarks/acados/protocol.py).
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.acados.protocol import protocol_stream, serve

ROOT = Path(__file__).resolve().parents[2]
NAME = "hexa"


@dataclass(frozen=True)
class _Rotor:
    position: tuple[float, float, float]
    axis: tuple[float, float, float]
    spin: float


@dataclass(frozen=True)
class SpecVehicle:
    """What cosim.physics.prediction reads of a vehicle, from the spec's ``vehicle`` table."""

    mass: float
    torque_coefficient: float
    rotor_radius: float
    rotors: tuple[_Rotor, ...]
    inertia: tuple[tuple[float, float, float], ...]

    @property
    def n_rotors(self) -> int:
        return len(self.rotors)

    @property
    def inertia_matrix(self) -> np.ndarray:
        return np.array(self.inertia, dtype=float)


def vehicle(spec: dict[str, Any]) -> SpecVehicle:
    v = spec["vehicle"]
    rotors = tuple(_Rotor(tuple(r["position"]), tuple(r["axis"]), float(r["spin"])) for r in v["rotors"])
    return SpecVehicle(float(v["mass"]), float(v["torque_coefficient"]), float(v["rotor_radius"]), rotors,
                       tuple(tuple(row) for row in v["inertia"]))


def model(spec: dict[str, Any]) -> Any:
    """AcadosModel with f from cosim.physics.prediction and the NLS outputs from controllers.nmpc.output."""
    from acados.acados_template import AcadosModel
    from casadi import SX, vertcat

    from controllers.nmpc.output import thesis_output
    from cosim.physics.prediction import PredictionModel

    f = PredictionModel(vehicle(spec)).continuous()
    y = thesis_output(f)
    nx, nu = f.size1_in(0), f.size1_in(1)
    x, u, p = SX.sym("x", nx), SX.sym("u", nu), SX.sym("p", f.size1_in(2))
    m = AcadosModel()
    m.name = NAME
    m.x, m.u, m.p = x, u, p
    m.xdot = SX.sym("xdot", nx)
    m.f_expl_expr = f(x, u, p)
    m.cost_y_expr = vertcat(y(x, u, p), u)
    m.cost_y_expr_e = y(x, SX.zeros(nu), p)
    return m


def _options(ocp: Any, spec: dict[str, Any], variant: str) -> None:
    o = ocp.solver_options
    o.tf = spec["horizon"] * spec["dt"]
    o.integrator_type = "ERK"
    o.sim_method_num_stages = 4
    o.sim_method_num_steps = 1
    o.nlp_solver_type = "SQP_RTI"
    o.qp_solver = "PARTIAL_CONDENSING_HPIPM"
    o.hessian_approx = "GAUSS_NEWTON"
    if variant == "matched":
        o.qp_solver_cond_N = spec["horizon"]
        o.hpipm_mode = "SPEED_ABS"
        o.qp_solver_iter_max = spec["qp_max_iter"]
        o.qp_solver_tol_stat = o.qp_solver_tol_eq = o.qp_solver_tol_ineq = o.qp_solver_tol_comp = spec["qp_tol"]
        o.qp_solver_warm_start = 2
        o.qp_solver_ric_alg = 1
        o.ext_fun_compile_flags = spec["cflags"]  # our generated code's optimisation flags (acados's: -O2)
    elif variant != "defaults":
        raise ValueError(f"variant {variant!r} is not matched or defaults")


def build_ocp(spec: dict[str, Any], variant: str) -> Any:
    """The AcadosOcp of the thesis OCP with ``variant``'s solver options."""
    from acados.acados_template import AcadosOcp

    ocp = AcadosOcp(acados_path=os.environ["ACADOS_SOURCE_DIR"])
    m = model(spec)
    ocp.model = m
    N, dt = spec["horizon"], spec["dt"]
    nx, nu = m.x.size1(), m.u.size1()
    ny = m.cost_y_expr.size1()
    ocp.dims.N = N
    q, qN, r = (np.asarray(spec[k], dtype=float) for k in ("q", "qN", "r"))
    c = ocp.cost
    c.cost_type, c.cost_type_e = "NONLINEAR_LS", "NONLINEAR_LS"
    c.W = np.diag(np.r_[q, r]) / dt
    c.W_e = np.diag(qN)
    c.yref, c.yref_e = np.zeros(ny), np.zeros(ny - nu)
    g_lo, g_hi, r_lo, r_hi = spec["bounds"]
    nb = nx - 12
    k = ocp.constraints
    k.x0 = np.r_[np.zeros(12), np.full(nb, 0.5 * (g_lo + g_hi))]
    k.idxbx = k.idxbx_e = np.arange(12, nx)
    k.lbx = k.lbx_e = np.full(nb, g_lo)
    k.ubx = k.ubx_e = np.full(nb, g_hi)
    k.idxbu, k.lbu, k.ubu = np.arange(nu), np.full(nu, r_lo), np.full(nu, r_hi)
    ocp.parameter_values = np.zeros(m.p.size1())
    _options(ocp, spec, variant)
    return ocp


def _export_dir(spec: dict[str, Any], tag: str) -> Path:
    """build/acados/<tag>-<hash of the spec and this file>: regenerated and rebuilt only when either changes."""
    key = hashlib.sha256(json.dumps(spec, sort_keys=True).encode() + Path(__file__).read_bytes()).hexdigest()
    return ROOT / "build" / "acados" / f"{tag}-{key[:16]}"


def solver(spec: dict[str, Any], variant: str) -> Any:
    """The compiled AcadosOcpSolver (cached under build/acados/)."""
    from acados.acados_template import AcadosOcpSolver

    out = _export_dir(spec, f"ocp-{variant}")
    ocp = build_ocp(spec, variant)
    ocp.code_export_directory = str(out / "c_generated_code")
    fresh = not (out / "ready").exists()
    out.mkdir(parents=True, exist_ok=True)
    s = AcadosOcpSolver(ocp, json_file=str(out / "ocp.json"), build=fresh, generate=fresh, verbose=False)
    (out / "ready").write_text(variant + "\n")
    return s


def check(spec: dict[str, Any], points: Path, out: Path) -> None:
    """acados's f (its model expression) and its ERK step with forward sensitivities at the given points."""
    from acados.acados_template import AcadosSim, AcadosSimSolver
    from casadi import Function

    pts = np.load(points)
    m = model(spec)
    f = Function("f", [m.x, m.u, m.p], [m.f_expl_expr])
    sim = AcadosSim(acados_path=os.environ["ACADOS_SOURCE_DIR"])
    sim.model = m
    sim.parameter_values = np.zeros(m.p.size1())
    sim.solver_options.T = spec["dt"]
    sim.solver_options.integrator_type = "ERK"
    sim.solver_options.num_stages, sim.solver_options.num_steps = 4, 1
    sim.solver_options.sens_forw = True
    d = _export_dir(spec, "sim")
    sim.code_export_directory = str(d / "c_generated_code")
    d.mkdir(parents=True, exist_ok=True)
    integrator = AcadosSimSolver(sim, json_file=str(d / "sim.json"), verbose=False)
    fs, phis, jacs = [], [], []
    for x, u, p in zip(pts["x"], pts["u"], pts["d"], strict=True):
        fs.append(np.asarray(f(x, u, p)).ravel())
        integrator.set("x", x)
        integrator.set("u", u)
        integrator.set("p", p)
        if integrator.solve() != 0:
            raise RuntimeError("acados integrator failed")
        phis.append(integrator.get("x"))
        jacs.append(integrator.get("S_forw"))
    np.savez(out, f=np.array(fs), phi=np.array(phis), jac=np.array(jacs))


SPEC_FIELDS = ("vehicle", "horizon", "dt", "q", "qN", "r", "bounds", "qp_tol", "qp_max_iter", "cflags")


def load_spec(path: Path) -> dict[str, Any]:
    """The spec, or ValueError naming the file and the field that is missing."""
    try:
        spec = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: {err}") from None
    missing = [k for k in SPEC_FIELDS if not isinstance(spec, dict) or k not in spec]
    if missing:
        raise ValueError(f"{path}: field {missing[0]!r} missing")
    return dict(spec)


def main(argv: list[str]) -> int:
    if not ((len(argv) == 4 and argv[0] == "check") or (len(argv) == 5 and argv[0] == "worker")):
        print("usage: python -m benchmarks.acados.ocp check SPEC POINTS OUT | worker SPEC VARIANT REPLAY OUT",
              file=sys.stderr)
        return 2
    try:
        spec = load_spec(Path(argv[1]))
        if argv[0] == "worker" and argv[2] not in ("matched", "defaults"):
            raise ValueError(f"VARIANT {argv[2]!r} is not matched or defaults")
    except ValueError as err:
        print(f"acados ocp: {err}", file=sys.stderr)
        return 2
    if argv[0] == "check":
        check(spec, Path(argv[2]), Path(argv[3]))
    else:
        run_worker(spec, argv[2], Path(argv[3]), Path(argv[4]), protocol_stream())
    return 0


def run_worker(spec: dict[str, Any], variant: str, replay: Path, out: Path, answers: Any) -> None:
    """Serve the replay's ticks through acados's ``variant``; on ``stop`` write the per-tick results to ``out``."""
    data = np.load(replay)
    x0s, yrefs, ds = data["x0"], data["yref"], data["d"]
    s = solver(spec, variant)
    N, nu = spec["horizon"], x0s.shape[1] - 12
    solve = getattr(s.shared_lib, f"{NAME}_acados_solve")
    solve.argtypes, solve.restype = [ctypes.c_void_p], ctypes.c_int
    capsule = ctypes.c_void_p(s.capsule)
    T = len(x0s)
    rows = np.zeros((T, 8))  # solve_ns, tick_ns, status, qp_iter, time_tot, time_lin, time_qp, time_qp_call
    u0 = np.zeros((T, nu))
    zeros_u = np.zeros(nu)
    last_d = np.zeros(ds.shape[1])

    def tick(k: int) -> None:
        nonlocal last_d
        t0 = time.perf_counter_ns()
        x0 = x0s[k]
        s.constraints_set(0, "lbx", x0)
        s.constraints_set(0, "ubx", x0)
        for j in range(N + 1 if k == 0 else 1):  # the first guess: x0 along the horizon, as ours
            s.set(j, "x", x0)
        for j in range(N):
            s.cost_set(j, "yref", np.r_[yrefs[k, :, j], zeros_u])
        s.cost_set(N, "yref", yrefs[k, :, N])
        if not np.array_equal(ds[k], last_d):
            last_d = ds[k]
            for j in range(N + 1):
                s.set(j, "p", last_d)
        t1 = time.perf_counter_ns()
        status = solve(capsule)
        t2 = time.perf_counter_ns()
        u0[k] = s.get(0, "u")
        qp_iter = s.get_stats("qp_iter")
        times = [float(np.ravel(s.get_stats(f))[0]) for f in ("time_tot", "time_lin", "time_qp", "time_qp_solver_call")]
        rows[k] = (t2 - t1, t2 - t0, status, float(np.sum(qp_iter)), *times)

    serve(tick, answers)
    np.savez(out, rows=rows, u0=u0)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
