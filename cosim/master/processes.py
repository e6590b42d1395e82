"""Controller processes: started as ``python -m <module> --connect … --run …``, logged, stopped cleanly.

A child's Zenoh credentials reach it through an inherited pipe (``--credentials-fd N``; only the descriptor's
number is on the command line), never through argv or the environment, which other local users can read.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cosim.bus.credentials import credential_pipe


@dataclass
class ControllerProcess:
    name: str
    module: str
    process: subprocess.Popen[bytes] | None  # None: attached (started by someone else)
    log_path: Path | None

    def alive(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def log_tail(self, lines: int = 15) -> str:
        if self.log_path is None or not self.log_path.exists():
            return ""
        return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])


def start_controller(name: str, module: str, endpoint: str, run_id: str, vehicle: Path, period: float,
                     params: dict[str, Any], log_dir: Path, rt_priority: int | None = None,
                     role: str | None = None, credentials: dict[str, Any] | None = None) -> ControllerProcess:
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f"{name}.log"
    target = [module] if module.endswith(".py") else ["-m", module]  # a controller file or a module
    cmd = [sys.executable, *target, "--connect", endpoint, "--run", run_id, "--name", name,
           "--vehicle", str(vehicle), "--period", repr(period), "--params", json.dumps(params)]
    if rt_priority is not None:
        cmd += ["--rt-priority", str(rt_priority)]
        if role is not None:
            cmd += ["--role", role]
    fds: tuple[int, ...] = ()
    if credentials is not None:
        fds = (credential_pipe(credentials),)
        cmd += ["--credentials-fd", str(fds[0])]
    log = log_path.open("wb")
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    try:
        # Own process group: Ctrl-C in the terminal reaches the master, which then stops its children in order.
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                start_new_session=True, pass_fds=fds)
    finally:
        log.close()
        for fd in fds:
            os.close(fd)
    return ControllerProcess(name, module, proc, log_path)


def stop_controllers(procs: list[ControllerProcess], grace_s: float = 3.0) -> None:
    """SIGTERM every child still running, wait up to ``grace_s``, then SIGKILL (and SIGCONT a stopped one)."""
    running = [p for p in procs if p.alive()]
    for p in running:
        assert p.process is not None
        for sig in (signal.SIGCONT, signal.SIGTERM):
            with contextlib.suppress(ProcessLookupError):
                p.process.send_signal(sig)
    deadline = time.monotonic() + grace_s
    for p in running:
        assert p.process is not None
        try:
            p.process.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.process.kill()
            p.process.wait(timeout=5)
