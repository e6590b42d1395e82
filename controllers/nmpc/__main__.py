"""`python -m controllers.nmpc --connect … --run …`: the nominal NMPC as a controller process."""

from controllers.nmpc.controller import NMPCController
from cosim.sdk import run_controller

raise SystemExit(run_controller(NMPCController))
