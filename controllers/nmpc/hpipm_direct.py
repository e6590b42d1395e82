"""The NMPC's RTI step on HPIPM directly: CasADi generates the linearisation, hpipm_rti.c drives HPIPM.

CasADi's conic ``hpipm`` plugin (:func:`controllers.nmpc.rti.build_rti`) re-creates every HPIPM structure on each
call, bounds all 18 states, pins x0 by lb = ub and warm-starts the primal only; profiling put most of the
closed-loop step in the extra IPM work that causes. This backend keeps HPIPM's memory for the life of the
controller, eliminates x0, bounds only γ and keeps the previous primal-dual solution as the warm start. It solves
the same QP (tests/test_nmpc_backends.py compares the two), uses the HPIPM and BLASFEO that ship in the casadi
wheel, and is still one call per tick (ctypes, preallocated buffers).

Build: ``lin(x, u, d) -> (φ, ∂φ/∂x, ∂φ/∂u)`` generated to C, compiled with hpipm_rti.c into one shared library,
cached under build/nmpc/<hash of every input> like the conic build.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import casadi as ca
import numpy as np

from controllers.nmpc.model import ModelDims
from controllers.nmpc.rti import BUILD_DIR, RtiLayout, RtiShape, build_key, build_once, generate_c, link_shared

DRIVER = Path(__file__).with_name("hpipm_rti.c")
N_STATS = 6  # status, iterations, max residuals (stat, eq, ineq, comp)
MODES = {"speed_abs": 0, "speed": 1, "balance": 2, "robust": 3}
STATUS_NAN = 3  # HPIPM: NaN in the solution; 1 (iteration cap) and 2 (minimum step) still give an iterate


def linearisation(phi: ca.Function, dims: ModelDims, n_params: int) -> ca.Function:
    """lin(x, u, d) -> (x⁺, A, B): one shooting interval and its Jacobians (CSE'd SX, generated to C)."""
    x, u, d = ca.SX.sym("x", dims.nx), ca.SX.sym("u", dims.nu), ca.SX.sym("d", n_params)
    xn = phi(x, u, d)
    # dense outputs: HPIPM reads column-major full matrices (a sparse Jacobian would be written as its nonzeros)
    return ca.Function("nmpc_lin", [x, u, d], [ca.densify(xn), ca.densify(ca.jacobian(xn, x)),
                                               ca.densify(ca.jacobian(xn, u))], {"cse": True})


class DirectRti:
    """rti(z) -> out for the packed layout of :class:`RtiLayout` with ``duals=False``; ``out`` ends with the QP
    stats (status, iterations, residuals). The returned array is reused by the next call."""

    def __init__(self, library: Path, layout: RtiLayout, shape: RtiShape) -> None:
        self.library = library
        self.layout = layout
        self._lib = ctypes.CDLL(str(library))
        self._lib.rti_create.restype = ctypes.c_void_p
        self._lib.rti_create.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_double, ctypes.c_int, ctypes.c_int]
        self._lib.rti_step.restype = ctypes.c_int
        self._lib.rti_step.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        self._lib.rti_free.argtypes = [ctypes.c_void_p]
        self._lib.rti_reset.argtypes = [ctypes.c_void_p]
        ric = {"square_root": 1, "classical": 0}[shape.riccati]
        handle = self._lib.rti_create(MODES[shape.hpipm_mode], shape.max_iter, shape.tol, shape.warm_start, ric)
        if not handle:
            raise RuntimeError(f"{library}: HPIPM memory could not be created")
        self._handle = ctypes.c_void_p(handle)
        self.out = np.zeros(layout.n_out)
        self._out_ptr = ctypes.c_void_p(self.out.ctypes.data)
        self._step = self._lib.rti_step
        self._free = self._lib.rti_free

    def __call__(self, z: np.ndarray) -> np.ndarray:
        if z.dtype != np.float64 or not z.flags.c_contiguous or z.size != self.layout.n_in:
            raise ValueError(f"rti: z must be a contiguous float64 vector of {self.layout.n_in}")
        self._step(self._handle, z.ctypes.data, self._out_ptr)
        return self.out

    def status(self) -> int:
        return int(self.out[self.layout.slices_out()["stats"]][0])

    def reset(self) -> None:
        self._lib.rti_reset(self._handle)

    def __del__(self) -> None:
        handle = getattr(self, "_handle", None)
        if handle is not None and handle.value:
            self._free(handle)
            self._handle = ctypes.c_void_p(0)


def compile_direct(phi: ca.Function, dims: ModelDims, shape: RtiShape, n_params: int, key: dict,
                   build_dir: Path = BUILD_DIR) -> DirectRti:
    """Generate, compile (once per distinct input) and load the direct RTI step."""
    layout = RtiLayout(dims.nx, dims.nu, shape.horizon, n_params, duals=False)
    defines = {"RTI_N": shape.horizon, "RTI_NX": dims.nx, "RTI_NU": dims.nu, "RTI_NP": n_params,
               "RTI_NBX": dims.n, "RTI_IBX0": 12}
    out = build_dir / build_key({**key, "backend": "hpipm_direct", "defines": defines,
                                 "driver": DRIVER.read_text()})
    lib = out / "nmpc_rti_direct.so"

    def build() -> None:
        lin_c = generate_c(linearisation(phi, dims, n_params), out, with_header=True)
        cmd = link_shared([DRIVER, lin_c], lib, [f"-D{k}={v}" for k, v in defines.items()])
        (out / "key.txt").write_text(" ".join(cmd) + "\n")

    build_once(lib, build)
    return DirectRti(lib, layout, shape)
