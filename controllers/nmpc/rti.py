"""One real-time-iteration step of the NMPC as a single CasADi Function, code-generated and compiled.

Direct multiple shooting over N intervals of ``dt`` with ERK4 (thesis §4.1); one Gauss–Newton SQP step per
control tick (RTI): linearise the dynamics along the previous solution, solve the structured QP with HPIPM,
take the full step. Everything — linearisation, QP assembly, HPIPM, update — is one Function, generated to C
and compiled with gcc, so a control tick costs one call from Python. QP variables are the absolute trajectory
w = [x0, u0, x1, u1, …, xN] (HPIPM's OCP ordering), constraints the linearised gaps
x_{k+1} = A_k x_k + B_k u_k + c_k, boxes on γ (state) and γ̇ (input), x0 fixed to the measurement; the cost is
the thesis's eq. 4.20 with y = [p, η, ṗ, ω, γ] (diagonal least squares per node, terminal and input terms).

Pitfalls of CasADi 3.8.2's HPIPM interface handled here (../shared/notes/nmpc-on-this-machine.md): the QP's
``lam_a`` output is used (else the MX Function segfaults), ``nu`` has N+1 entries, ``inf`` is 1e3, failures
are reported by status instead of raising (an iteration-capped QP is accepted), and the five
``d_ocp_qp_ipm_arg`` fields that generated code leaves uninitialised are set to HPIPM's defaults.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca

from cosim import codegen
from cosim.physics.prediction import ModelDims

BUILD_DIR = codegen.BUILD_ROOT / "nmpc"
CFLAGS = ["-O3", "-march=x86-64-v2", "-fPIC", "-shared", "-fno-math-errno"]


@dataclass(frozen=True)
class RtiShape:
    """What is fixed at compile time (everything else — weights, bounds, references — is a runtime input)."""

    horizon: int = 20  # N shooting intervals
    dt: float = 0.02  # s per interval
    substeps: int = 1  # RK4 steps per interval
    hpipm_mode: str = "speed"
    max_iter: int = 30
    tol: float = 1e-6
    extra_hpipm: tuple[tuple[str, float], ...] = ()  # further HPIPM options, e.g. (("pred_corr", 0),)
    riccati: str = "square_root"  # or "classical": an HPIPM option CasADi does not expose (set in the C code)
    warm_start: int = 2  # direct backend: 0 none, 1 primal, 2 primal and dual (the conic plugin: primal only)
    backend: str = "hpipm_direct"  # or "casadi_conic": CasADi's conic hpipm plugin (see hpipm_direct.py)


BIG = 1e3  # HPIPM's "infinity" for unbounded boxes (pitfall 3)


def build_rti(phi: ca.Function, dims: ModelDims, shape: RtiShape, n_params: int) -> ca.Function:
    """rti(z) -> z⁺ with z = [x0, X, U, Xref, q, qN, r, d, bounds, lam_a, lam_x] packed (see RtiLayout).

    ``q``, ``qN`` (nx) and ``r`` (nu) are diagonal weights; ``bounds`` = [γ_min, γ_max, γ̇_min, γ̇_max];
    ``d`` (n_params) the model parameters (the per-rotor disturbance of the DO-NMPC).
    """
    N, nx, nu = shape.horizon, dims.nx, dims.nu
    lin_map = _linearisation(phi, nx, nu, n_params).map(N, "serial")

    x0 = ca.MX.sym("x0", nx)
    X = ca.MX.sym("X", nx, N + 1)
    U = ca.MX.sym("U", nu, N)
    Xref = ca.MX.sym("Xref", nx, N + 1)
    q, qN, r = ca.MX.sym("q", nx), ca.MX.sym("qN", nx), ca.MX.sym("r", nu)
    d = ca.MX.sym("d", n_params)
    bounds = ca.MX.sym("bounds", 4)
    n_w = N * (nx + nu) + nx
    lam_a0, lam_x0 = ca.MX.sym("lam_a", N * nx), ca.MX.sym("lam_x", n_w)

    A, g_rhs = _gap_constraints(lin_map, X, U, d)
    H, g = _tracking_cost(q, qN, r, Xref, nu)
    lbx, ubx = _boxes(x0, bounds, N, dims)

    w_guess = ca.vertcat(*[ca.vertcat(X[:, k], U[:, k]) for k in range(N)], X[:, N])
    solver = ca.conic("qp", "hpipm", {"h": H.sparsity(), "a": A.sparsity()}, _qp_options(shape, nx, nu))
    sol = solver(h=H, g=g, a=A, lba=g_rhs, uba=g_rhs, lbx=lbx, ubx=ubx, x0=w_guess, lam_a0=lam_a0, lam_x0=lam_x0)
    w = sol["x"]
    X_new = ca.horzcat(*[w[k * (nx + nu) : k * (nx + nu) + nx] for k in range(N + 1)])
    U_new = ca.horzcat(*[w[k * (nx + nu) + nx : (k + 1) * (nx + nu)] for k in range(N)])
    inputs = [x0, X, U, Xref, q, qN, r, d, bounds, lam_a0, lam_x0]
    return _packed(inputs, [X_new, U_new, sol["lam_a"], sol["lam_x"]])


def _linearisation(phi: ca.Function, nx: int, nu: int, n_params: int) -> ca.Function:
    """lin(x, u, d) -> (φ, ∂φ/∂x, ∂φ/∂u) on SX, mapped over the horizon by the caller."""
    xs, us, ds = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("d", n_params)
    xn = phi(xs, us, ds)
    return ca.Function("lin", [xs, us, ds], [xn, ca.jacobian(xn, xs), ca.jacobian(xn, us)], {"cse": True})


def _gap_constraints(lin_map: ca.Function, X: ca.MX, U: ca.MX, d: ca.MX) -> tuple[ca.MX, ca.MX]:
    """The equality rows (A, rhs) of the QP: the dynamics linearised along the previous solution (X̄, Ū).

    Linearised gap rows: A_k x_k + B_k u_k − x_{k+1} = −c_k with c_k = φ(X̄_k, Ū_k) − A_k X̄_k − B_k Ū_k.
    """
    (nx, n_nodes), nu = X.shape, U.shape[0]
    N = n_nodes - 1
    n_w = N * (nx + nu) + nx
    Xn, As, Bs = lin_map(X[:, :N], U, ca.repmat(d, 1, N))
    blocks = []
    rhs = []
    eye = ca.MX(ca.DM.eye(nx))
    for k in range(N):
        A_k = As[:, k * nx : (k + 1) * nx]
        B_k = Bs[:, k * nu : (k + 1) * nu]
        row = []
        if k > 0:
            row.append(ca.MX(nx, k * (nx + nu)))
        row += [A_k, B_k, -eye]
        tail = n_w - (k + 1) * (nx + nu) - nx
        if tail > 0:
            row.append(ca.MX(nx, tail))
        blocks.append(ca.horzcat(*row))
        c_k = Xn[:, k] - A_k @ X[:, k] - B_k @ U[:, k]
        rhs.append(-c_k)
    return ca.vertcat(*blocks), ca.vertcat(*rhs)


def _tracking_cost(q: ca.MX, qN: ca.MX, r: ca.MX, Xref: ca.MX, nu: int) -> tuple[ca.MX, ca.MX]:
    """Cost ½ Σ ‖x_k − xref_k‖²_q + ½ ‖x_N − xref_N‖²_qN + ½ Σ ‖u_k‖²_r  →  H diagonal, g = −H w_ref."""
    N = Xref.shape[1] - 1
    h_diag = ca.vertcat(*([ca.vertcat(q, r)] * N), qN)
    w_ref = ca.vertcat(*[ca.vertcat(Xref[:, k], ca.MX.zeros(nu)) for k in range(N)], Xref[:, N])
    return ca.diag(h_diag), -h_diag * w_ref


def _boxes(x0: ca.MX, bounds: ca.MX, N: int, dims: ModelDims) -> tuple[ca.MX, ca.MX]:
    """Bounds on w: x0 fixed to the measurement, γ and γ̇ boxed, the other states free (±BIG)."""
    nx, nu, n = dims.nx, dims.nu, dims.n
    inf_x = ca.MX(ca.DM.ones(12) * BIG)
    stage_lb = ca.vertcat(-inf_x, ca.repmat(bounds[0], n, 1), ca.repmat(bounds[2], nu, 1))
    stage_ub = ca.vertcat(inf_x, ca.repmat(bounds[1], n, 1), ca.repmat(bounds[3], nu, 1))
    lbx = ca.vertcat(x0, bounds[2] * ca.MX.ones(nu), *([stage_lb] * (N - 1)), stage_lb[:nx])
    ubx = ca.vertcat(x0, bounds[3] * ca.MX.ones(nu), *([stage_ub] * (N - 1)), stage_ub[:nx])
    return lbx, ubx


def _qp_options(shape: RtiShape, nx: int, nu: int) -> dict[str, Any]:
    """Options of CasADi's hpipm conic plugin: the OCP structure and the IPM's mode, budget and tolerances."""
    N, tol = shape.horizon, shape.tol
    return {
        "N": N, "nx": [nx] * (N + 1), "nu": [nu] * N + [0], "ng": [0] * (N + 1), "inf": BIG,
        "error_on_fail": False,
        "hpipm": {"mode": shape.hpipm_mode, "warm_start": 1, "iter_max": shape.max_iter,
                  "res_g_max": tol, "res_b_max": tol, "res_d_max": tol, "res_m_max": tol,
                  **dict(shape.extra_hpipm)},
    }


def _packed(inputs: list[ca.MX], outputs: list[ca.MX]) -> ca.Function:
    """nmpc_rti(z) -> z_next over the concatenated ``inputs`` and ``outputs``.

    One packed vector in, one out: a single Python -> C crossing per tick (each numpy argument costs µs).
    """
    z = ca.MX.sym("z", sum(v.numel() for v in inputs))
    pieces, offset = [], 0
    for v in inputs:
        pieces.append(ca.reshape(z[offset : offset + v.numel()], v.shape))
        offset += v.numel()
    unpack = ca.Function("unpack", [z], pieces)
    core = ca.Function("core", inputs, [ca.vertcat(*(ca.vec(o) for o in outputs))])
    return ca.Function("nmpc_rti", [z], [core(*unpack(z))], ["z"], ["z_next"])


@dataclass(frozen=True)
class RtiLayout:
    """Offsets of the packed input z = [x0, X, U, Yref, q, qN, r, d, bounds(, lam_a, lam_x)] and output
    [X, U, lam_a, lam_x] (conic backend, ``duals``) or [X, U, stats] (direct backend, which keeps its duals),
    column-major matrices, so Python fills and reads slices of one array. ``ny`` is the size of the tracked
    output (the conic backend tracks the states: ny = nx)."""

    nx: int
    nu: int
    N: int
    n_params: int
    duals: bool = True
    ny: int = 0  # 0: nx

    def sizes_in(self) -> list[tuple[str, int]]:
        nx, nu, N = self.nx, self.nu, self.N
        ny = self.ny or nx
        n_w = N * (nx + nu) + nx
        sizes = [("x0", nx), ("X", nx * (N + 1)), ("U", nu * N), ("Yref", ny * (N + 1)), ("q", ny), ("qN", ny),
                 ("r", nu), ("d", self.n_params), ("bounds", 4)]
        return sizes + ([("lam_a", N * nx), ("lam_x", n_w)] if self.duals else [])

    def sizes_out(self) -> list[tuple[str, int]]:
        sizes = dict(self.sizes_in())
        names = ("X", "U", "lam_a", "lam_x") if self.duals else ("X", "U")
        return [(name, sizes[name]) for name in names] + ([] if self.duals else [("stats", 6)])

    @property
    def n_in(self) -> int:
        return sum(size for _, size in self.sizes_in())

    @property
    def n_out(self) -> int:
        return sum(size for _, size in self.sizes_out())

    def slices_in(self) -> dict[str, slice]:
        return _slices(self.sizes_in())

    def slices_out(self) -> dict[str, slice]:
        return _slices(self.sizes_out())


def _slices(sizes: list[tuple[str, int]]) -> dict[str, slice]:
    out, offset = {}, 0
    for name, size in sizes:
        out[name] = slice(offset, offset + size)
        offset += size
    return out


# --- code generation (cached by cosim.codegen) -------------------------------------------------------------
_UNINITIALISED = {  # HPIPM's defaults for the fields CasADi's generated code leaves unset (pitfall 8)
    "dual_gap_max": "1e15", "lam0_min": "1e-16", "t0_min": "1e-16", "t0_init": "2", "update_fact_exit": "0",
}


def _patch_hpipm_arg(source: str) -> str:
    """Set the uninitialised d_ocp_qp_ipm_arg fields next to CasADi's own option assignments."""
    pattern = re.compile(r"^(\s*)(\w+)\.hpipm_options\.mode = (\d+);$", re.MULTILINE)
    if not pattern.search(source):
        raise RuntimeError("generated NMPC code has no hpipm_options.mode assignment: cannot patch HPIPM options")

    def add(match: re.Match[str]) -> str:
        indent, prefix = match.group(1), match.group(2)
        extra = "".join(f"\n{indent}{prefix}.hpipm_options.{k} = {v};" for k, v in _UNINITIALISED.items())
        return match.group(0) + extra

    source = pattern.sub(add, source)
    # A capped IPM (status 1, iteration limit) is a fixed computational budget, which is what RTI wants: keep
    # its iterate instead of failing the whole step (pitfall 7: generated code fails on any non-zero status).
    status = re.compile(r"if \((\w+)\.return_status!=0\) \{")
    if not status.search(source):
        raise RuntimeError("generated NMPC code has no HPIPM status check: cannot patch it")
    return status.sub(lambda m: f"if ({m.group(1)}.return_status!=0 && {m.group(1)}.return_status!=1) {{", source)


def casadi_dir() -> Path:
    return Path(ca.__file__).resolve().parent


def link_args() -> list[str]:
    """Against the HPIPM and BLASFEO that ship in the casadi wheel."""
    cdir = casadi_dir()
    return ["-I", str(cdir / "include"), "-L", str(cdir), "-lhpipm", "-lblasfeo", f"-Wl,-rpath,{cdir}", "-lm"]


def compile_rti(fn: ca.Function, key: dict, build_dir: Path = BUILD_DIR) -> tuple[ca.Function, Path]:
    """Generate C for ``fn``, patch it, compile it once per distinct input (:mod:`cosim.codegen`), load it."""
    classical = key.get("shape", key).get("riccati", "square_root") == "classical"

    def generate() -> dict[str, str]:
        source = _patch_hpipm_arg(codegen.generate_sources(fn, "nmpc_rti", with_header=False)["nmpc_rti.c"])
        if classical:
            source = re.sub(r"(\w+)\.hpipm_options\.square_root_alg = 1;", r"\1.hpipm_options.square_root_alg = 0;",
                            source)
        return {"nmpc_rti.c": source}

    # CasADi's serialisation of fn leaves out the options of the conic node inside it (measured: tol and max_iter
    # give the same bytes), so the key carries them explicitly through ``key`` (the shape).
    inputs = [codegen.function_key(fn), key, classical, Path(__file__).read_bytes().hex()]
    lib = codegen.cached_library(build_dir.name, "nmpc_rti", inputs, generate, CFLAGS, link_args(), note=key,
                                 root=build_dir.parent)
    return ca.external("nmpc_rti", str(lib)), lib

