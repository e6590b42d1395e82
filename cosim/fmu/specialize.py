"""Per-rotor-count variants of the hot step function, exact by construction.

``mr_step`` is written for MAX_ROTORS rotors, each term multiplied by its ``rotor[i].active`` flag. For the
common rotor counts the FMU also carries ``mr_step_r<n>``: the same Function with the flags fixed (1 for the
first n rotors, 0 for the rest) and the parameter-only terms that become constants folded in, so CasADi's
on-the-fly simplification drops the inactive rotors' work (6 rotors: 20 % fewer operations, 4: 37 %). Only
exact simplifications happen (x*0 -> 0, x*1 -> x, x+0 -> x), so a variant's results equal the generic one's.
The C model picks the variant matching ``n_rotors`` (fmus/src/model.c).
"""

from __future__ import annotations

import casadi as ca

from cosim.physics.params import MAX_ROTORS, N_PARAMS, PARAM_INDEX

ROTOR_VARIANTS = (4, 6)  # the shipped vehicles' rotor counts (crazyflie21, fiberthex)


def step_variant(functions: dict[str, ca.Function], n_rotors: int) -> ca.Function:
    """``mr_step`` specialised to ``n_rotors`` active rotors (same inputs and outputs)."""
    step, derive = functions["mr_step"], functions["mr_derive"]
    P = ca.SX.sym("P", N_PARAMS)
    entries = [P[k] for k in range(N_PARAMS)]
    for i in range(1, MAX_ROTORS + 1):
        entries[PARAM_INDEX[f"rotor[{i}].active"]] = ca.SX(1.0 if i <= n_rotors else 0.0)
    P_fixed = ca.vertcat(*entries)
    derived = derive(P_fixed)
    D = ca.SX.sym("D", derived.numel())
    # Parameter-only terms that the fixed flags make constant (an inactive rotor's allocation column: 0).
    D_arg = ca.vertcat(*[derived[k] if derived[k].is_constant() else D[k] for k in range(derived.numel())])
    args = [ca.SX.sym(step.name_in(k), step.sparsity_in(k)) for k in range(step.n_in())]
    names_in = [step.name_in(k) for k in range(step.n_in())]
    p_slot, d_slot = names_in.index("P"), names_in.index("D")
    call = list(args)
    call[p_slot], call[d_slot] = P_fixed, D_arg
    outs = step(*call)
    inputs = list(args)
    inputs[p_slot], inputs[d_slot] = P, D
    return ca.Function(f"mr_step_r{n_rotors}", inputs, list(outs), names_in,
                       [step.name_out(k) for k in range(step.n_out())], {"cse": True})
