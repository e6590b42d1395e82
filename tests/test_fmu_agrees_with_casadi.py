"""The compiled FMU is the CasADi model and nothing else: same trajectory to 1e-9 with every effect on."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cosim.config.effects import Effects
from cosim.config.environment import Environment
from cosim.config.fmu_parameters import plant_parameters
from cosim.config.vehicle import Vehicle
from cosim.fmu.casadi_stepper import ReferencePlant
from cosim.plant.fmi import FmiInstance


def test_fmu_matches_casadi_over_1000_steps_all_effects(
    fmu_path: Path, fiberthex: Vehicle, small_room: Environment
) -> None:
    effects = Effects.all_on().model_copy(update={
        "rotor_loss": Effects().rotor_loss.model_copy(update={"enabled": True, "efficiency": [1, 1, 0.85]}),
        "force_offset": Effects().force_offset.model_copy(update={"enabled": True, "offsets": [0, 0, 2.6, 0, 0, 2.6]}),
        "com_offset": Effects().com_offset.model_copy(update={"enabled": True, "offset": (0.01, -0.005, 0.02)}),
    })
    # Near the +x wall, low over the floor, close to the ceiling: every proximity term is non-zero.
    params = plant_parameters(fiberthex, small_room, effects, initial_position=(0.5, 0.3, 0.4), seed=7)
    reference = ReferencePlant(params)
    hover = fiberthex.hover_forces()
    rng = np.random.default_rng(1)
    with FmiInstance(fmu_path) as fmu:
        fmu.configure(params)
        fmu.initialize()
        n_out = len(reference.outputs)
        np.testing.assert_allclose(fmu.outputs[:n_out], reference.outputs, rtol=0, atol=1e-12)
        worst = 0.0
        for k in range(1000):
            cmd = hover + 0.3 * rng.standard_normal(len(hover))  # open loop, varied commands
            external = 0.2 * rng.standard_normal(6)
            fmu.set_external_wrench(external)
            fmu.step(cmd, 0.004)
            reference.step(cmd, 0.004, external)
            diff = np.max(np.abs(fmu.outputs[:n_out] - reference.outputs))
            diff_meas = np.max(np.abs(fmu.outputs[n_out:] - reference.measured))
            worst = max(worst, diff, diff_meas)
            assert diff < 1e-9 and diff_meas < 1e-9, f"step {k}: FMU and CasADi differ by {max(diff, diff_meas):.3g}"
        # The effects really were active (a trivially-zero comparison would prove nothing).
        for name in ("ground.fz", "ceiling.fz", "wall.fx", "turbulence.fx", "drag.fx", "rotor_loss.fz",
                     "force_offset.fz", "com_offset.tx", "external.fx"):
            assert abs(fmu.get(name)) > 1e-6, f"{name} is zero: the effect was not exercised"
        assert worst < 1e-9
