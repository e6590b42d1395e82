"""`cosim run --listen tls/... --tls-config` with a controller attached over mutual TLS, started by hand."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

from cosim.bus.remote import controller_tls, master_tls, write_tls_entries
from cosim.bus.session import free_port, wait_for
from tests.master_helpers import REPO
from tests.test_remote_namespace import _make_certificates, needs_openssl


@needs_openssl
def test_run_over_mutual_tls_with_an_attached_controller(tmp_path: Path) -> None:
    certs = _make_certificates(tmp_path / "tls", "127.0.0.1")
    master_cfg = write_tls_entries(tmp_path / "master.json",
                                   master_tls(certs["ca"], certs["master_cert"], certs["master_key"], mutual=True))
    ctl_cfg = write_tls_entries(tmp_path / "controller.json",
                                controller_tls(certs["ca"], certs["controller_cert"], certs["controller_key"]))
    scenario = tmp_path / "tls.toml"
    scenario.write_text(f'''name = "tls"
duration = 2.0
seed = 1
vehicle = "{REPO}/scenarios/vehicles/fiberthex.toml"
environment = "{REPO}/scenarios/environments/big_room.toml"
[timing]
mode = "realtime"
period = 0.01
[reference]
kind = "hover"
position = [0.0, 0.0, 1.0]
[[controllers]]
name = "remote"
module = "controllers.geometric"
active = true
attach = true
''')
    endpoint = f"tls/127.0.0.1:{free_port()}"
    run = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(scenario), "--listen", endpoint,
                            "--tls-config", str(master_cfg), "--run-id", "tls-run", "--out", str(tmp_path)],
                           cwd=REPO, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    # The run's credentials for the attached controller: a 0600 file the master writes as it starts.
    credentials = tmp_path / "tls-run" / "private" / "remote.json"
    assert wait_for(lambda: credentials.exists() or run.poll() is not None, 60.0) and run.poll() is None
    time.sleep(0.1)  # written whole by one write() after an exclusive create
    ctl = subprocess.Popen([sys.executable, "-m", "controllers.geometric", "--connect", endpoint, "--run",
                            "tls-run", "--name", "remote", "--tls-config", str(ctl_cfg),
                            "--credentials", str(credentials)],
                           cwd=REPO, text=True, stderr=subprocess.PIPE)
    try:
        _, err = run.communicate(timeout=120)
        assert run.returncode == 0, err
        assert ctl.wait(timeout=20) == 0
    finally:
        for p in (run, ctl):
            if p.poll() is None:
                p.kill()
    manifest = json.loads((tmp_path / "tls-run" / "manifest.json").read_text())
    assert manifest["status"] == "completed" and manifest["endpoint"] == endpoint
    assert manifest["timing"]["remote"]["proposals"] >= 190
    assert manifest["bus"]["authenticated_sessions"] == 1


@needs_openssl
def test_a_tls_controller_without_the_run_credentials_is_refused(tmp_path: Path) -> None:
    """mTLS alone admits any holder of a CA-signed certificate; the run's ACL still wants its own password."""
    certs = _make_certificates(tmp_path / "tls", "127.0.0.1")
    master_cfg = master_tls(certs["ca"], certs["master_cert"], certs["master_key"], mutual=True)
    ctl_cfg = controller_tls(certs["ca"], certs["controller_cert"], certs["controller_key"])
    from cosim.bus.credentials import RunCredentials, make_private_dir
    from cosim.bus.session import open_session

    creds = RunCredentials("r", ["remote"])
    endpoint = f"tls/127.0.0.1:{free_port()}"
    master = open_session(listen=[endpoint], tls=master_cfg, auth=creds.master_entries(make_private_dir(tmp_path)))
    good = open_session(connect=[endpoint], tls=ctl_cfg, auth=creds.controller_entries("remote"))
    bad = open_session(connect=[endpoint], tls=ctl_cfg)
    try:
        assert wait_for(lambda: len(list(master.info.peers_zid())) == 1, 10.0)
        time.sleep(1.0)
        assert len(list(master.info.peers_zid())) == 1 and list(bad.info.peers_zid()) == []
        assert len(list(good.info.peers_zid())) == 1
    finally:
        for s in (good, bad, master):
            s.close()


def test_tls_endpoint_without_settings_is_a_clear_error(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "controllers.geometric", "--connect", "tls/127.0.0.1:7447",
                           "--run", "r"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "--tls-config" in proc.stderr and "Traceback" not in proc.stderr
