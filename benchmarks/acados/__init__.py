"""acados beside our RTI: its own virtual environment (venv.py), the thesis OCP in acados (ocp.py, run by that
environment's python) and the replay workers both sides run (worker.py); benchmarks/nmpc_acados.py drives them."""
