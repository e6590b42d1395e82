"""Physics written once, in CasADi: rigid body, rotors and environment effects.

The FMU's C code is generated from these expressions, the controllers' nominal model is the same rigid body
without the effects, and identification fits the same effect terms with free parameters.
"""
