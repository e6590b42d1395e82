"""How the replay workers take turns: the driver writes ``run a b`` on a worker's stdin, the worker runs ticks
a..b-1 and answers ``ok`` on its protocol stream; ``stop`` ends it. Standard library only, because both virtual
environments import it.

Why a separate protocol stream: acados's code generation and ``make`` print to stdout, so the worker moves fd 1
onto stderr at start and answers on a duplicate of the original stdout.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from typing import IO


def protocol_stream() -> IO[str]:
    """The original stdout for answers; everything else written to fd 1 from now on goes to stderr."""
    sys.stdout.flush()
    out = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)
    return out


def serve(tick: Callable[[int], None], answers: IO[str], commands: IO[str] | None = None) -> None:
    """``ready``, then one ``ok`` per ``run a b`` after ticks a..b-1; returns at ``stop`` or end of input."""
    answers.write("ready\n")
    for line in commands or sys.stdin:
        words = line.split()
        if not words or words[0] == "stop":
            break
        if words[0] != "run" or len(words) != 3:
            answers.write(f"error unknown command {line.strip()!r}\n")
            continue
        for k in range(int(words[1]), int(words[2])):
            tick(k)
        answers.write("ok\n")
