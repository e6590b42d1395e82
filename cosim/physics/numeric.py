"""Evaluate a small CasADi Function per control tick at the cost of the arithmetic, not of the call.

A plain ``f(numpy, ...)`` converts every argument to a DM and every result back (tens of µs for a law of a few
hundred operations; the geometric controller's law: ~45 µs per call, of which ~3 µs is arithmetic).
:meth:`casadi.Function.buffer` evaluates in place on memory the caller owns: the arguments and results here are
numpy arrays bound once. One instance per caller and thread (the buffers are its state).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike


class Buffers:
    """``f``'s inputs and outputs as flat numpy arrays (its nonzeros, column-major) bound to its FunctionBuffer:
    fill :attr:`inputs`, call :meth:`evaluate`, read :attr:`outputs`. The one place the binding is made, for the
    per-tick laws here and identification's mapped candidates."""

    def __init__(self, f: ca.Function) -> None:
        self.inputs = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self.outputs = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        self._buffer, self.evaluate = f.buffer()  # the buffer object must outlive every evaluation
        for i, a in enumerate(self.inputs):
            self._buffer.set_arg(i, memoryview(a))  # type: ignore[arg-type,call-arg]  # the stub lacks this overload
        for i, r in enumerate(self.outputs):
            self._buffer.set_res(i, memoryview(r))  # type: ignore[arg-type,call-arg]


class NumericFunction:
    """``f`` with dense inputs and outputs, evaluated through preallocated buffers.

    ``__call__`` returns fresh arrays shaped like ``f``'s outputs (column vectors flattened to 1-D), so a result
    may be kept across calls.
    """

    def __init__(self, f: ca.Function) -> None:
        symbols: list[Any] = f.sx_in() if f.is_a("SXFunction") else f.mx_in()
        dense = ca.Function(f.name(), symbols, [ca.densify(o) for o in f.call(symbols)])
        self._shapes = [dense.size_out(i) for i in range(dense.n_out())]
        self._buffers = Buffers(dense)

    def evaluate(self, *args: ArrayLike) -> Sequence[np.ndarray]:
        """Every output of ``f`` at ``args`` (matrices column-major as CasADi stores them, reshaped)."""
        b = self._buffers
        if len(args) != len(b.inputs):
            raise TypeError(f"expected {len(b.inputs)} arguments, got {len(args)}")
        for slot, value in zip(b.inputs, args):
            slot[:] = np.ravel(value, order="F")
        b.evaluate()
        return [r.reshape(shape, order="F").copy() if shape[1] > 1 else r.copy()
                for r, shape in zip(b.outputs, self._shapes)]

    def __call__(self, *args: ArrayLike) -> np.ndarray:
        """The first output of ``f`` at ``args``."""
        return self.evaluate(*args)[0]
