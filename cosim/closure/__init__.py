"""Model closure, closed: ``cosim identify`` with its ``--closed-loop`` stage, which flies the master.

It sits above the master (the sweep layer) so that :mod:`cosim.identify` (below the master) never imports it
(import contract ``identify-not-closure``): :func:`~cosim.closure.commands.run_closure` runs identification
(:func:`cosim.identify.commands.identify_log`), the closed-loop flights of :mod:`~cosim.closure.closed_loop`,
then writes result.json and the report once (:func:`cosim.identify.commands.write_outcome`);
:func:`~cosim.closure.commands.identify_cmd` is the command line.
"""
