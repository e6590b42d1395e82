"""``python -m cosim.cli``: the ``cosim`` command (subprocesses and ``make thesis`` start it this way)."""

from cosim.cli import main

main()
