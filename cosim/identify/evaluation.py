"""Fast numpy evaluation of the candidates' CasADi functions, and the model-side smoothing of their wrenches.

A nonlinear law (refitted at several parameter points), or any candidate once it has been evaluated on
``COMPILE_AFTER_SAMPLES`` samples, is compiled to C once (:func:`compiled`, cached under build/identify/ by its
expression): the results are bitwise those of CasADi's virtual machine, 4–7× sooner (the ground law on 12 000
samples: 120 -> 18 ms; 0.2–0.6 s to compile on a cache miss, ~10 ms to load on a hit). A linear term, evaluated
once per search, stays on the virtual machine. Evaluation goes through maps of at most :data:`CHUNK` samples.
"""

from __future__ import annotations

from collections.abc import Callable

import casadi as ca
import numpy as np

from cosim import codegen
from cosim.identify.samples import Samples
from cosim.physics.numeric import Buffers

#: Samples evaluated (all calls together, this one included) at which a candidate's Function is compiled: the
#: virtual machine's ~10 µs per sample of a proximity law, 0.2 s here, is what a compile costs on a cache miss.
COMPILE_AFTER_SAMPLES = 20_000
CFLAGS = ["-O3", "-fPIC", "-shared", "-fno-math-errno"]  # no -ffast-math: the VM's results bit for bit


def compiled(fn: ca.Function) -> ca.Function:
    """``fn`` as a compiled library (built once per distinct expression); ``fn`` itself where no C compiler
    works (the virtual machine gives the same numbers, slower)."""
    name = fn.name()
    try:
        lib = codegen.cached_library("identify", name, [codegen.function_key(fn), CFLAGS],
                                     lambda: codegen.generate_sources(fn, name, with_header=False), CFLAGS,
                                     note={"identify candidate": name})
    except codegen.CodegenError:
        return fn
    return ca.external(name, str(lib))


class Buffered:
    """A mapped CasADi Function evaluated through its FunctionBuffer: numpy in, numpy out, no DM conversions
    (which cost more than the evaluation itself at thousands of samples)."""

    def __init__(self, fn: ca.Function, m: int, k: int) -> None:
        self.fn, self.m, self.k = fn, m, k
        ns = fn.size1_in(0)
        self._buffers = Buffers(fn)  # dense (ns·m, k) -> (6·m, 6·k·m), column-major
        (s_flat, self.theta), (pred_flat, jac_flat) = self._buffers.inputs, self._buffers.outputs
        self.s = s_flat.reshape((ns, m), order="F")
        self.pred = pred_flat.reshape((6, m), order="F")
        self.jac = jac_flat.reshape((6, k * m), order="F")
        self.call = self._buffers.evaluate

    def __call__(self, matrix: np.ndarray, idx: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        np.take(matrix, idx, axis=1, out=self.s)
        self.theta[:] = theta
        self.call()
        jac = self.jac.T.reshape(self.m, self.k, 6).transpose(0, 2, 1)
        return self.pred.T.copy(), jac.copy()


#: Largest map a candidate is evaluated through: building CasADi's map costs ~3 µs per mapped sample (34 ms for
#: 12 000), so longer index sets go in chunks of this size (one map per length up to it, built once, reused).
CHUNK = 2048


def evaluate_chunked(chunk: Callable[[int], Buffered], matrix: np.ndarray, idx: np.ndarray, theta: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Prediction (M, 6) and Jacobian (M, 6, k) at samples ``idx`` through the maps ``chunk(size)``."""
    m = len(idx)
    if m <= CHUNK:
        return chunk(m)(matrix, idx, theta)
    parts = [chunk(len(part))(matrix, part, theta) for part in np.array_split(idx, np.arange(CHUNK, m, CHUNK))]
    return np.concatenate([p for p, _ in parts]), np.concatenate([j for _, j in parts])


def smooth_wrench(samples: Samples, w: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Body wrenches (N, 6[, k]) smoothed like the residual's model side (forces in the world frame), at ``idx``
    (many samples: through the O(N) :meth:`Samples.smooth_all`, the same numbers, cheaper than the windows)."""
    flat = w.reshape(len(w), 6, -1)
    force = np.matmul(samples.R, flat[:, 0:3])
    if len(idx) * samples.window * samples.force_passes >= len(samples):
        force_world = samples.smooth_all(force, samples.force_passes)[idx]
        torque = samples.smooth_all(flat[:, 3:6])[idx]
    else:
        force_world = samples.smooth_at(force, idx, samples.force_passes)
        torque = samples.smooth_at(flat[:, 3:6], idx)
    out = np.concatenate([np.matmul(samples.R[idx].transpose(0, 2, 1), force_world), torque], axis=1)
    return out.reshape((len(idx), *w.shape[1:]))


_MATRIX_CACHE: dict[int, tuple[Samples, np.ndarray]] = {}


def samples_matrix(samples: Samples) -> np.ndarray:
    """:meth:`Samples.matrix`, computed once per Samples object."""
    hit = _MATRIX_CACHE.get(id(samples))
    if hit is None or hit[0] is not samples:
        if len(_MATRIX_CACHE) > 8:
            _MATRIX_CACHE.clear()
        hit = (samples, samples.matrix())
        _MATRIX_CACHE[id(samples)] = hit
    return hit[1]


