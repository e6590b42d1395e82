"""``cosim status | swap | stop RUN``: talk to a running run's master over one authenticated Zenoh session.

:func:`run_link` opens that session (the run's endpoint from its manifest, the owner's CLI credentials from
``RUN/private/``, ``--tls-config``); :meth:`RunLink.request` sends a control message until the master confirms.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from cosim.bus.credentials import cli_entries
from cosim.cli.common import tls_entries
from cosim.config.errors import ConfigError
from cosim.console import console, fail

T = TypeVar("T")
RunsDir = Annotated[Path, typer.Option(help="where the runs are")]
TlsConfig = Annotated[Path | None, typer.Option(help="Zenoh TLS settings (JSON) for a tls/ run")]


def resolve_run(run: str, runs_dir: Path) -> tuple[str, Path]:
    """The run id and directory of RUN: an id under ``--runs-dir``, or the directory the run printed
    (``runs/<run_id>/``, any ``--out`` path). Neither: one line, exit 2."""
    from cosim.bus.keys import NAME_PATTERN

    if NAME_PATTERN.fullmatch(run) and _has_manifest(runs_dir / run):
        return run, runs_dir / run
    path = Path(run)
    if run and _has_manifest(path):
        run_id = _manifest(path / "manifest.json").get("run_id")
        if not isinstance(run_id, str) or NAME_PATTERN.fullmatch(run_id) is None:
            raise fail(f"{path / 'manifest.json'}: run_id: missing or not a valid run id ({run_id!r})")
        return run_id, path
    if NAME_PATTERN.fullmatch(run):
        raise fail(f"{runs_dir / run / 'manifest.json'}: no such run (looked in --runs-dir {runs_dir}; "
                   "or give the run directory the run printed)")
    raise fail(f"{run}: not a run directory (no manifest.json there) nor a run id in --runs-dir {runs_dir}")


def _has_manifest(path: Path) -> bool:
    try:
        return (path / "manifest.json").is_file()
    except OSError:  # a name too long, a directory that cannot be read
        return False


def _manifest(path: Path) -> dict:
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise fail(f"{path}: unreadable manifest ({exc})") from None
    if not isinstance(manifest, dict):
        raise fail(f"{path}: not a run manifest (a JSON object expected)")
    return manifest


def running_manifest(run_dir: Path) -> dict:
    """``RUN_DIR/manifest.json`` (the master rewrites it: ``status`` is "running" while it flies)."""
    path = run_dir / "manifest.json"
    if not path.exists():
        raise fail(f"{path}: no such run")
    manifest = _manifest(path)
    for key in ("status", "controllers"):
        if key not in manifest:
            raise fail(f"{path}: {key}: missing (not a run manifest)")
    return manifest


@dataclass
class RunLink:
    """One session to a run's master: control messages out, live status queries in."""

    run: str
    manifest: dict
    session: Any  # zenoh.Session

    def status(self, timeout: float = 2.0) -> dict | None:
        """The master's live status (tick, t, active, overruns, mode), or None if it does not answer in time."""
        from cosim.bus.keys import status_key

        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for reply in self.session.get(status_key(self.run), timeout=0.5):
                if reply.ok is not None:
                    result: dict = json.loads(bytes(reply.ok.payload))
                    return result
            time.sleep(0.05)
        return None

    def request(self, command: str, args: dict, confirmed: Callable[[], T | None], timeout: float,
                settle: float = 0.1) -> T | None:
        """Send ``command`` every cycle (a message may arrive before the master subscribes) until
        ``confirmed()`` returns something, which is returned; None once ``timeout`` s passed without."""
        from cosim.bus.keys import control_key
        from cosim.bus.messages import ControlMsg, encode

        pub = self.session.declare_publisher(control_key(self.run))
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            pub.put(encode(ControlMsg(self.run, 0, 0.0, 1, command, args)))
            time.sleep(settle)
            result = confirmed()
            if result is not None:
                return result
        return None


@contextmanager
def run_link(run: str, run_dir: Path, manifest: dict, tls_config: Path | None) -> Iterator[RunLink]:
    """An authenticated session to the master of ``run`` (bad ``--tls-config``: one line, exit 2)."""
    from cosim.bus.session import open_session

    endpoint = manifest.get("endpoint")
    if not isinstance(endpoint, str):
        raise fail(f"{run_dir / 'manifest.json'}: endpoint: missing (not a running run's manifest)")
    try:
        tls, auth = tls_entries(tls_config), cli_entries(run_dir)
    except ConfigError as exc:
        raise fail(str(exc)) from None
    import zenoh

    try:
        session = open_session(connect=[endpoint], tls=tls, auth=auth)
    except (zenoh.ZError, ValueError) as exc:  # a manifest's endpoint that is not one
        raise fail(f"{run_dir / 'manifest.json'}: endpoint: cannot connect to {endpoint!r} ({exc})") from None
    try:
        yield RunLink(run, manifest, session)
    finally:
        session.close()


def _must_run(run: str, run_dir: Path) -> dict:
    manifest = running_manifest(run_dir)
    if manifest["status"] != "running":
        raise fail(f"{run}: not running (status {manifest['status']})")
    return manifest


RunArg = Annotated[str, typer.Argument(help="run id, or the run directory the run printed (runs/<run_id>/)")]


def status(run: RunArg, runs_dir: RunsDir = Path("runs"), tls_config: TlsConfig = None) -> None:
    """Live tick, active controller and overruns of a running run (or the final numbers of a finished one)."""
    run, run_dir = resolve_run(run, runs_dir)
    manifest = running_manifest(run_dir)
    if manifest["status"] != "running":
        try:
            tls_entries(tls_config), cli_entries(run_dir)  # bad files: an error whatever the state
        except ConfigError as exc:
            raise fail(str(exc)) from None
        console.print(f"{run}: {manifest['status']}, {manifest.get('ticks', 0)} ticks, "
                      f"active at end {manifest['controllers'].get('active_at_end')}")
        for name, t in manifest.get("timing", {}).items():
            p50, p99 = (math.nan if t[k] is None else t[k] for k in ("p50_ms", "p99_ms"))  # null: no proposal
            console.print(f"  {name}: p50 {p50:.3f} ms, p99 {p99:.3f} ms, overruns {t['overruns']}")
        return
    with run_link(run, run_dir, manifest, tls_config) as link:
        live = link.status()
    if live is None:
        raise fail(f"{run}: manifest says running but the master at {manifest['endpoint']} does not answer", 1)
    console.print(f"{run}: tick {live['tick']} (t = {live['t']:.2f} s), active {live['active']}, "
                  f"overruns {live['overruns']}, mode {live['mode']}")


def swap(run: RunArg, controller: Annotated[str, typer.Argument(help="controller to make active")],
         runs_dir: RunsDir = Path("runs"), tls_config: TlsConfig = None) -> None:
    """Make CONTROLLER the active one at the next tick of a running run."""
    run, run_dir = resolve_run(run, runs_dir)
    manifest = _must_run(run, run_dir)
    names = [c["name"] for c in manifest["controllers"].get("all", [])]
    if controller not in names:
        raise fail(f"controller {controller!r} is not in run {run} (has: {', '.join(names)})")
    with run_link(run, run_dir, manifest, tls_config) as link:
        def swapped() -> dict | None:
            live = link.status(timeout=0.5)
            return live if live is not None and live["active"] == controller else None

        live = link.request("swap", {"controller": controller}, swapped, timeout=5.0)
    if live is None:
        raise fail(f"{run}: the master did not confirm the swap to {controller} within 5 s "
                   "(is that controller connected? see events.jsonl)", 1)
    console.print(f"{run}: active controller is now {controller} (tick {live['tick']})")


def stop(run: RunArg, runs_dir: RunsDir = Path("runs"), tls_config: TlsConfig = None,
         timeout: Annotated[float, typer.Option(help="seconds to wait for the run to end")] = 10.0) -> None:
    """End a running run at its next tick (recorded as "stopped"; children stopped, log kept)."""
    run, run_dir = resolve_run(run, runs_dir)
    manifest = _must_run(run, run_dir)
    with run_link(run, run_dir, manifest, tls_config) as link:
        def ended() -> bool | None:
            return True if running_manifest(run_dir)["status"] != "running" else None

        done = link.request("stop_run", {}, ended, timeout=timeout, settle=0.2)
    if done is None:
        raise fail(f"{run}: the master did not stop within {timeout:.0f} s (see events.jsonl)", 1)
    console.print(f"{run}: stopped")
