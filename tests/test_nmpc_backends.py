"""The direct HPIPM backend (hpipm_rti.c) solves the same QP as CasADi's conic hpipm plugin.

Both are given the same packed inputs along a closed loop with a reference step and a tight rate bound, so the
γ̇ boxes are active on part of the horizon; both solve to a tight tolerance from a cold start. The direct layout
is the conic one without the trailing dual warm-start fields, so the same z serves both. (One difference is by
design: the direct step linearises stage 0 at the measured x0 rather than at the warm start's first node.)
"""

from __future__ import annotations

import numpy as np

from controllers.nmpc.controller import NMPCController
from controllers.nmpc.hpipm_direct import DirectRti
from controllers.runtime import Measurement
from cosim.config.effects import Effects
from cosim.config.environment import Environment
from cosim.config.vehicle import Vehicle
from cosim.fmu.parameters import plant_parameters
from cosim.fmu.plant_fmu import PlantFMU

TIGHT = {"hpipm_mode": "balance", "qp_tol": 1e-9, "qp_max_iter": 100, "force_rate_limit": 20.0}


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
    with PlantFMU(fmu_path) as plant:
        plant.configure(plant_parameters(fiberthex, Environment(), Effects(), initial_position=(0, 0, 1.0)))
        plant.initialize()
        i = plant.output_index["meas_px"]
        for k in range(150):
            y = plant.outputs[i : i + 13]
            ref = np.array([0.3, -0.2, 1.4]) if k >= 20 else np.array([0.0, 0.0, 1.0])  # a step at tick 20
            m = Measurement(k, k * period, y[0:3].copy(), y[3:7].copy(), y[7:10].copy(), y[10:13].copy(), ref,
                            np.zeros(3), np.zeros(3), 0.0, period, True)
            plant.step(conic.step(m), period)
    assert saturated > 10  # the rate bounds were active in many of the compared QPs
    assert max(diffs) < 1e-5, max(diffs)
