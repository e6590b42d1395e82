"""The NMPC's RTI step on HPIPM directly: CasADi generates the linearisation, hpipm_rti.c drives HPIPM.

CasADi's conic ``hpipm`` plugin (:func:`controllers.nmpc.rti.build_rti`) re-creates every HPIPM structure on each
call, bounds all 18 states, pins x0 by lb = ub and warm-starts the primal only; profiling put most of the
closed-loop step in the extra IPM work that causes. This backend keeps HPIPM's memory for the life of the
controller, eliminates x0, bounds only γ and keeps the previous primal-dual solution as the warm start. It solves
the same QP (tests/test_nmpc_backends.py compares the two) and is still one call per tick (ctypes, preallocated
buffers). It links against the HPIPM + BLASFEO that :func:`cosim.blasfeo.select` picks: the AVX2/FMA build where
the CPU has it, else the generic one inside the casadi wheel (same answers to ~1e-13, tests/test_nmpc_blasfeo.py).

Build: ``lin(x, u, d) -> (φ, ∂φ/∂x, ∂φ/∂u)`` generated to C, compiled with hpipm_rti.c into one shared library,
cached by :mod:`cosim.codegen` under build/nmpc/<hash of φ and y, this module, the driver, the flags and the
HPIPM build's directory>.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import casadi as ca
import numpy as np

from controllers.nmpc.rti import BUILD_DIR, CFLAGS, RtiLayout, RtiShape
from cosim import blasfeo, codegen
from cosim.physics.prediction import ModelDims

DRIVER = Path(__file__).with_name("hpipm_rti.c")
N_STATS = 6  # status, iterations, max residuals (stat, eq, ineq, comp)
MODES = {"speed_abs": 0, "speed": 1, "balance": 2, "robust": 3}
STATUS_NAN = 3  # HPIPM: NaN in the solution; 1 (iteration cap) and 2 (minimum step) still give an iterate


def linearisation(phi: ca.Function, output: ca.Function, dims: ModelDims, n_params: int) -> list[ca.Function]:
    """The per-node QP data, generated to C with the sparsity of the model exploited:

    nmpc_lin(x̄, ū, d, y_ref, w) -> (x⁺, A, B, Q, S, R_y, q, r_y) for the shooting nodes and
    nmpc_out(x̄, ū, d, y_ref, w) -> (Q, q) for the terminal one: φ and its Jacobians, and the Gauss–Newton cost of
    ½‖y(x̄, ū) + C δx + D δu − y_ref‖²_W in absolute variables (C = ∂y/∂x, D = ∂y/∂u, e = y − y_ref − C x̄ − D ū):
    Q = CᵀWC, S = DᵀWC, R_y = DᵀWD, q = CᵀWe, r_y = DᵀWe. Dense outputs: the driver reads column-major full
    matrices. One SX graph with CSE, so y and φ share their common terms (a GP mean is evaluated once per node).
    At k = 0, where x̄ = x0 is a constant, the driver adds back S x0 to r_y (there is no C δx term)."""
    ny = output.size1_out(0)
    x, u, d = ca.SX.sym("x", dims.nx), ca.SX.sym("u", dims.nu), ca.SX.sym("d", n_params)
    yref, w = ca.SX.sym("yref", ny), ca.SX.sym("w", ny)
    xn, y = phi(x, u, d), output(x, u, d)
    C, D = ca.jacobian(y, x), ca.jacobian(y, u)
    W = ca.diag(w)
    e = y - yref - C @ x - D @ u
    cost = [C.T @ W @ C, D.T @ W @ C, D.T @ W @ D, C.T @ (w * e), D.T @ (w * e)]
    args = [x, u, d, yref, w]
    lin = ca.Function("nmpc_lin", args, [ca.densify(v) for v in (xn, ca.jacobian(xn, x), ca.jacobian(xn, u),
                                                                   *cost)], {"cse": True})
    # The terminal node has no input variable: ū is a constant there, so e has no D ū term.
    e_terminal = y - yref - C @ x
    out = ca.Function("nmpc_out", args, [ca.densify(cost[0]), ca.densify(C.T @ (w * e_terminal))], {"cse": True})
    return [lin, out]


class DirectRti:
    """rti(z) -> out for the packed layout of :class:`RtiLayout` with ``duals=False``; ``out`` ends with the QP
    stats (status, iterations, residuals). The returned array is reused by the next call."""

    def __init__(self, library: Path, layout: RtiLayout, shape: RtiShape, build: str = "generic") -> None:
        self.library = library
        self.blasfeo = build  # which HPIPM + BLASFEO it is linked against (cosim.blasfeo)
        self.layout = layout
        self._lib = ctypes.CDLL(str(library))
        self._lib.rti_create.restype = ctypes.c_void_p
        self._lib.rti_create.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_double, ctypes.c_int, ctypes.c_int]
        self._lib.rti_step.restype = ctypes.c_int
        self._lib.rti_step.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        self._lib.rti_free.argtypes = [ctypes.c_void_p]
        self._lib.rti_reset.argtypes = [ctypes.c_void_p]
        self._lib.rti_scale.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double]
        ric = {"square_root": 1, "classical": 0}[shape.riccati]
        handle = self._lib.rti_create(MODES[shape.hpipm_mode], shape.max_iter, shape.tol, shape.warm_start, ric)
        if not handle:
            raise RuntimeError(f"{library}: HPIPM memory could not be created")
        self._handle = ctypes.c_void_p(handle)
        self.out = np.zeros(layout.n_out)
        self._out_ptr = ctypes.c_void_p(self.out.ctypes.data)
        self._n_in = layout.n_in
        self._step = self._lib.rti_step
        self._free = self._lib.rti_free

    def __call__(self, z: np.ndarray) -> np.ndarray:
        if z.dtype != np.float64 or not z.flags.c_contiguous or z.size != self._n_in:
            raise ValueError(f"rti: z must be a contiguous float64 vector of {self.layout.n_in}")
        self._step(self._handle, z.ctypes.data, self._out_ptr)
        return self.out

    def scale(self, force_scale: float = 1.0, rate_scale: float = 1.0) -> None:
        """γ and γ̇ inside the QP in units of 1/scale N and N/s (hpipm_rti.c's rti_scale; 1, 1: today's QP): the
        same solution, another interior-point path (fewer iterations where γ rests on its bounds, docs/timing.md).
        A runtime setting, so not part of the compiled library's key."""
        self._lib.rti_scale(self._handle, force_scale, rate_scale)

    def reset(self) -> None:
        self._lib.rti_reset(self._handle)

    def __del__(self) -> None:
        handle = getattr(self, "_handle", None)
        if handle is not None and handle.value:
            self._free(handle)
            self._handle = ctypes.c_void_p(0)


def compile_direct(phi: ca.Function, output: ca.Function, dims: ModelDims, shape: RtiShape, n_params: int,
                   key: dict, build_dir: Path = BUILD_DIR, hpipm: blasfeo.HpipmBuild | None = None) -> DirectRti:
    """Generate, compile (once per distinct input) and load the direct RTI step tracking ``output``, on ``hpipm``
    (default: :func:`cosim.blasfeo.select`'s choice for this process)."""
    hpipm = hpipm or blasfeo.select()
    ny = output.size1_out(0)
    layout = RtiLayout(dims.nx, dims.nu, shape.horizon, n_params, duals=False, ny=ny)
    defines = {"RTI_N": shape.horizon, "RTI_NX": dims.nx, "RTI_NU": dims.nu, "RTI_NY": ny, "RTI_NP": n_params,
               "RTI_NBX": dims.n, "RTI_IBX0": 12, **hpipm.defines()}
    def generate() -> dict[str, str]:
        return codegen.generate_sources(linearisation(phi, output, dims, n_params), "nmpc_lin", with_header=True)

    inputs = [codegen.function_key(phi, output), n_params, Path(__file__).read_bytes().hex()]
    lib = codegen.cached_library(build_dir.name, "nmpc_rti_direct", inputs, generate, CFLAGS,
                                 [*(f"-D{k}={v}" for k, v in defines.items()), *hpipm.link_args()],
                                 extra_files=[DRIVER], note={**key, "backend": "hpipm_direct", "blasfeo": hpipm.name},
                                 root=build_dir.parent)
    return DirectRti(lib, layout, shape, hpipm.name)
