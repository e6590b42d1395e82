"""The expression type of the physics terms.

Every term works on CasADi SX (the FMU and the NMPC), MX (identification with free parameters), DM and plain
floats. CasADi's operators mix these freely at run time, but its stubs cannot express that to a type
checker (SX * MX unions explode into hundreds of false errors), so the alias is deliberately ``Any``.
"""

from __future__ import annotations

from typing import Any, TypeAlias

Expr: TypeAlias = Any
