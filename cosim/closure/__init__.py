"""Model closure, closed: ``cosim identify`` with its ``--closed-loop`` stage, which flies the master.

It sits above the master (the sweep layer) so that :mod:`cosim.identify` (below the master) never imports it:
:func:`~cosim.closure.commands.run_closure` is identification (:func:`cosim.identify.run_identification`) plus
the closed-loop flights of :mod:`~cosim.closure.closed_loop`; :func:`~cosim.closure.commands.identify_cmd` is
the command line.
"""
