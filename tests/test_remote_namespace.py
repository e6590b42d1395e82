"""Controllers on another host, emulated by a network namespace on this machine (a veth pair, 10.200.x.y):
`cosim run --listen tcp/<veth address>:PORT` on the host, `ip netns exec NS python -m controllers.geometric
--connect …` inside; and Zenoh TLS / mutual TLS built by cosim.bus.remote, on loopback and across the veth.

Namespaces need root (CAP_SYS_ADMIN and CAP_NET_ADMIN); where they are not permitted those tests skip, saying
why. Every namespace and link made here is deleted in the fixture's teardown.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from cosim.bus.remote import (
    check_remote_endpoint,
    controller_tls,
    is_loopback_endpoint,
    load_tls_entries,
    master_tls,
    open_remote_session,
    remote_session_config,
    tls_entries,
    write_tls_entries,
)
from cosim.bus.remote import main as remote_main
from cosim.bus.session import free_port, wait_for
from cosim.config.errors import ConfigError
from cosim.master.recorder import load_ticks
from tests.master_helpers import REPO, SCENARIOS

OPENSSL = shutil.which("openssl")
needs_openssl = pytest.mark.skipif(OPENSSL is None, reason="openssl is needed to make test certificates")


# --- helpers ---------------------------------------------------------------------------------------------------


def _sh(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(list(args), capture_output=True, text=True, check=check, timeout=30)


@dataclass(frozen=True)
class Netns:
    name: str
    host_ip: str  # this end of the veth pair (the "master host")
    ns_ip: str  # the namespace's end (the "controller host")

    def exec(self, *cmd: str) -> list[str]:
        return ["ip", "netns", "exec", self.name, *cmd]


@pytest.fixture
def netns() -> Iterator[Netns]:
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root (ip netns add): not running as root")
    if shutil.which("ip") is None:
        pytest.skip("iproute2 ('ip') is not installed")
    tag = f"{os.getpid() % 10000}{int(time.time() * 1000) % 100:02d}"
    subnet = 1 + os.getpid() % 250
    name, host_if, ns_if = f"cosim-test-{tag}", f"cosh{tag}", f"cosn{tag}"
    made = _sh("ip", "netns", "add", name, check=False)
    if made.returncode != 0:
        pytest.skip(f"network namespaces are not permitted here: {made.stderr.strip()}")
    ns = Netns(name, f"10.200.{subnet}.1", f"10.200.{subnet}.2")
    try:
        _sh("ip", "link", "add", host_if, "type", "veth", "peer", "name", ns_if)
        _sh("ip", "link", "set", ns_if, "netns", name)
        _sh("ip", "addr", "add", f"{ns.host_ip}/24", "dev", host_if)
        _sh("ip", "link", "set", host_if, "up")
        _sh(*ns.exec("ip", "addr", "add", f"{ns.ns_ip}/24", "dev", ns_if))
        _sh(*ns.exec("ip", "link", "set", ns_if, "up"))
        _sh(*ns.exec("ip", "link", "set", "lo", "up"))
        yield ns
    except subprocess.CalledProcessError as err:
        pytest.skip(f"could not set up the veth pair: {err.stderr.strip()}")
    finally:
        _sh("ip", "netns", "del", name, check=False)  # takes the namespace's veth end, and so the pair, with it
        _sh("ip", "link", "del", host_if, check=False)


def _free_port_on(address: str) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((address, 0))
        return int(s.getsockname()[1])


def _make_certificates(folder: Path, ip: str) -> dict[str, Path]:
    """A throw-away CA, and master / controller certificates (EC P-256) for ``ip`` and localhost."""
    assert OPENSSL is not None
    folder.mkdir(parents=True, exist_ok=True)
    ca_key, ca = folder / "ca.key", folder / "ca.pem"
    _sh(OPENSSL, "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
        "-keyout", str(ca_key), "-out", str(ca), "-days", "2", "-subj", "/CN=cosim test CA",
        "-addext", "basicConstraints=critical,CA:TRUE", "-addext", "keyUsage=critical,keyCertSign,cRLSign")
    out = {"ca": ca}
    for who in ("master", "controller", "stranger"):
        key, csr, cert, ext = (folder / f"{who}.{s}" for s in ("key", "csr", "pem", "ext"))
        _sh(OPENSSL, "req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
            "-keyout", str(key), "-out", str(csr), "-subj", f"/CN={who}")
        ext.write_text(f"subjectAltName=IP:{ip},IP:127.0.0.1,DNS:localhost\nbasicConstraints=CA:FALSE\n"
                       "keyUsage=digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n")
        if who == "stranger":  # signed by a CA of its own: not one the master trusts
            _sh(OPENSSL, "req", "-x509", "-key", str(key), "-in", str(csr), "-out", str(cert), "-days", "2",
                "-copy_extensions", "copyall")
        else:
            _sh(OPENSSL, "x509", "-req", "-in", str(csr), "-CA", str(ca), "-CAkey", str(ca_key), "-CAcreateserial",
                "-out", str(cert), "-days", "2", "-extfile", str(ext))
        out[f"{who}_key"], out[f"{who}_cert"] = key, cert
    return out


#: Run in the "controller host": connect with the TLS entries in argv[2]; publish until the master acknowledges
#: (exit 0) or argv[3] seconds pass (exit 3).
_CLIENT = textwrap.dedent("""
    import json, sys, time
    from cosim.bus.remote import open_remote_session
    session = open_remote_session(connect=[sys.argv[1]], tls=json.loads(sys.argv[2]))
    acked = []
    session.declare_subscriber("cosim/tls-test/ack", lambda s: acked.append(1))
    pub = session.declare_publisher("cosim/tls-test/data")
    end = time.monotonic() + float(sys.argv[3])
    while not acked and time.monotonic() < end:
        pub.put(b"hello over tls")
        time.sleep(0.05)
    session.close()
    raise SystemExit(0 if acked else 3)
""")


def _delivered(endpoint: str, master_entries: dict, client_entries: dict, prefix: list[str],
               seconds: float = 2.5) -> bool:
    """Does a message from a client process (run under ``prefix``) reach a master session over ``endpoint``
    within ``seconds`` of the client's session opening? (The client stops early once the master answers.)"""
    got: list[bytes] = []
    master = open_remote_session(listen=[endpoint], tls=master_entries)
    try:
        master.declare_subscriber("cosim/tls-test/data", lambda s: got.append(s.payload.to_bytes()))
        ack = master.declare_publisher("cosim/tls-test/ack")
        proc = subprocess.Popen([*prefix, sys.executable, "-c", _CLIENT, endpoint, json.dumps(client_entries),
                                 str(seconds)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
        try:
            while proc.poll() is None:
                if got:
                    ack.put(b"ok")
                time.sleep(0.02)
            _, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)
        assert proc.returncode in (0, 3), err
    finally:
        master.close()
    return bool(got)


# --- a controller in another namespace ---------------------------------------------------------------------------


def test_controller_in_another_namespace_flies_against_a_master_on_the_veth(netns: Netns, tmp_path: Path) -> None:
    port = _free_port_on(netns.host_ip)
    endpoint, run_id = f"tcp/{netns.host_ip}:{port}", "remote-ns"
    scenario = tmp_path / "remote.toml"
    scenario.write_text(textwrap.dedent(f"""
        name = "remote"
        duration = 1.0
        seed = 2
        vehicle = "{SCENARIOS / 'vehicles' / 'fiberthex.toml'}"
        environment = "{SCENARIOS / 'environments' / 'small_room.toml'}"
        [timing]
        mode = "lockstep"
        lockstep_timeout = 5.0
        [effects]
        turbulence = {{ enabled = true }}
        noise = {{ enabled = true }}
        [reference]
        kind = "hover"
        position = [0.0, 0.0, 1.0]
        [[controllers]]
        name = "pid"
        module = "controllers.geometric"
        active = true
        attach = true
    """))
    master = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(scenario), "--listen", endpoint,
                               "--run-id", run_id, "--out", str(tmp_path / "runs"), "--insecure"], cwd=REPO, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    controller = None
    try:
        credentials = tmp_path / "runs" / run_id / "private" / "pid.json"
        assert wait_for(lambda: credentials.exists() or master.poll() is not None, 60.0), "no credentials file"
        controller = subprocess.Popen(netns.exec(sys.executable, "-m", "controllers.geometric", "--connect", endpoint,
                                                 "--run", run_id, "--name", "pid", "--credentials", str(credentials)),
                                      cwd=REPO, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        out, err = master.communicate(timeout=90)
        assert master.returncode == 0, (out, err)
        controller.wait(timeout=30)  # it leaves when the master's liveliness token goes
    finally:
        for proc in (master, controller):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)
    run_dir = tmp_path / "runs" / run_id
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert manifest["status"] == "completed" and manifest["ticks"] == 250
    assert manifest["endpoint"] == endpoint and manifest["controllers"]["all"][0]["attach"] is True
    assert manifest["timing"]["pid"]["proposals"] == 250 and manifest["timing"]["pid"]["invalid"] == 0
    ticks = load_ticks(run_dir)
    assert bool(ticks["pid__received"].all())
    # Deadlines include the network: latency is taken at the master (publication → arrival), so it is the
    # controller's solve time plus two trips across the veth, tick by tick.
    latency, solve = ticks["latency_ms"].to_numpy(), ticks["solve_ms"].to_numpy()
    assert np.all(np.isfinite(latency)) and np.all(latency > solve)
    error = np.hypot(ticks["true_px"] - ticks["ref_px"], ticks["true_py"] - ticks["ref_py"])
    assert float(error.max()) < 0.05  # it flew
    # Only the address asked for listens: nothing on loopback at that port.
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(1.0)
        assert s.connect_ex(("127.0.0.1", port)) != 0


@needs_openssl
def test_mutual_tls_across_the_namespace(netns: Netns, tmp_path: Path) -> None:
    certs = _make_certificates(tmp_path / "tls", netns.host_ip)
    master = master_tls(certs["ca"], certs["master_cert"], certs["master_key"], mutual=True)
    endpoint = f"tls/{netns.host_ip}:{_free_port_on(netns.host_ip)}"
    trusted = controller_tls(certs["ca"], certs["controller_cert"], certs["controller_key"])
    assert _delivered(endpoint, master, trusted, netns.exec(), seconds=20)
    endpoint = f"tls/{netns.host_ip}:{_free_port_on(netns.host_ip)}"
    assert not _delivered(endpoint, master, controller_tls(certs["ca"]), netns.exec())  # no client certificate


# --- TLS on loopback (no root needed) ------------------------------------------------------------------------------


@needs_openssl
def test_tls_and_mutual_tls_on_loopback(tmp_path: Path) -> None:
    certs = _make_certificates(tmp_path / "tls", "127.0.0.1")

    def endpoint() -> str:
        return f"tls/127.0.0.1:{free_port()}"

    server_only = master_tls(certs["ca"], certs["master_cert"], certs["master_key"])
    assert _delivered(endpoint(), server_only, controller_tls(certs["ca"]), [], seconds=20)
    # The controller checks the master's certificate against its CA: a master it cannot verify is refused.
    assert not _delivered(endpoint(), server_only, controller_tls(certs["stranger_cert"]), [])
    mutual = master_tls(certs["ca"], certs["master_cert"], certs["master_key"], mutual=True)
    assert _delivered(endpoint(), mutual, controller_tls(certs["ca"], certs["controller_cert"],
                                                         certs["controller_key"]), [], seconds=20)
    stranger = controller_tls(certs["ca"], certs["stranger_cert"], certs["stranger_key"])
    assert not _delivered(endpoint(), mutual, stranger, [])  # a certificate the master's CA did not sign


def test_tls_entries_are_zenoh_config_entries(tmp_path: Path) -> None:
    for name in ("ca.pem", "cert.pem", "key.pem"):
        (tmp_path / name).write_text("-----BEGIN CERTIFICATE-----\n")
    ca, cert, key = (tmp_path / n for n in ("ca.pem", "cert.pem", "key.pem"))
    entries = master_tls(ca, cert, key, mutual=True)
    assert entries["transport/link/tls/enable_mtls"] is True
    assert entries["transport/link/tls/listen_certificate"] == str(cert.resolve())
    assert entries["transport/link/tls/root_ca_certificate"] == str(ca.resolve())
    config = remote_session_config(listen=["tls/127.0.0.1:0"], tls=entries)  # zenoh accepts every key
    assert json.loads(config.get_json("transport/link/tls/enable_mtls")) is True
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("listen/endpoints")) == ["tls/127.0.0.1:0"]
    path = write_tls_entries(tmp_path / "tls.json", controller_tls(ca, cert, key))
    assert load_tls_entries(path)["transport/link/tls/connect_private_key"] == str(key.resolve())
    with pytest.raises(ConfigError, match="listen_private_key"):
        tls_entries(listen_certificate=cert)
    with pytest.raises(ConfigError, match="no such file"):
        controller_tls(tmp_path / "missing.pem")
    with pytest.raises(ConfigError, match="root_ca_certificate"):
        tls_entries(listen_certificate=cert, listen_private_key=key, enable_mtls=True)
    (tmp_path / "bad.json").write_text('{"transport/link/tls/server_certificate": "x"}')
    with pytest.raises(ConfigError, match="unknown TLS setting"):
        load_tls_entries(tmp_path / "bad.json")
    with pytest.raises(ValueError, match="need TLS settings"):
        remote_session_config(connect=["tls/127.0.0.1:7447"])
    # The command-line helper writes one side's entries; bad input is exit code 2.
    assert remote_main(["master", "--ca", str(ca), "--cert", str(cert), "--key", str(key), "--mtls",
                        "-o", str(tmp_path / "m.json")]) == 0
    assert load_tls_entries(tmp_path / "m.json") == master_tls(ca, cert, key, mutual=True)
    assert remote_main(["controller", "-o", str(tmp_path / "c.json")]) == 2


def test_endpoints() -> None:
    assert check_remote_endpoint("tls/master.lab:7447") == "tls/master.lab:7447"
    for bad in ("udp/1.2.3.4:1", "tcp/1.2.3.4", "tls/h:70000", "tcp/a b:1"):
        with pytest.raises(ValueError):
            check_remote_endpoint(bad)
    assert is_loopback_endpoint("tcp/127.0.0.1:7447") and is_loopback_endpoint("tls/[::1]:1")
    assert is_loopback_endpoint("tcp/localhost:1")
    assert not is_loopback_endpoint("tcp/0.0.0.0:7447") and not is_loopback_endpoint("tcp/10.200.0.1:7447")
