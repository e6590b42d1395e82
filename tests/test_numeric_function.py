"""cosim.physics.numeric: the in-place evaluation gives what CasADi's own call gives, for vectors and matrices."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from cosim.physics.numeric import NumericFunction
from cosim.physics.rigid_body import euler_to_rotation


def test_matches_casadi_call_for_a_matrix_output_and_keeps_results_apart() -> None:
    eta = ca.SX.sym("eta", 3)
    f = ca.Function("R", [eta], [euler_to_rotation(eta)])
    fast = NumericFunction(f)
    rng = np.random.default_rng(3)
    first = rng.uniform(-1, 1, 3)
    kept = fast(first)
    for _ in range(20):
        e = rng.uniform(-1, 1, 3)
        np.testing.assert_allclose(fast(e), np.asarray(f(e)), rtol=0, atol=1e-15)
    np.testing.assert_allclose(kept, np.asarray(f(first)), rtol=0, atol=1e-15)  # not overwritten by later calls


def test_sparse_outputs_come_back_dense_and_several_inputs_in_order() -> None:
    a, b = ca.SX.sym("a", 2), ca.SX.sym("b", 3)
    f = ca.Function("f", [a, b], [ca.vertcat(a[0] * b[2], 0, b[1] - a[1]), ca.diag(b)])
    fast = NumericFunction(f)
    y, d = fast.evaluate([1.0, 2.0], [3.0, 4.0, 5.0])
    np.testing.assert_array_equal(y, [5.0, 0.0, 2.0])
    np.testing.assert_array_equal(d, np.diag([3.0, 4.0, 5.0]))
    with pytest.raises(TypeError, match="expected 2 arguments"):
        fast([1.0, 2.0])
