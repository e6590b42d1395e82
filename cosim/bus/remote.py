"""Controllers on other hosts: explicit Zenoh endpoints and optional TLS / mutual TLS (zenoh 1.x).

A controller on another machine attaches to a master by an explicit endpoint: the master listens where it is
told (``cosim run … --listen tcp/ADDR:PORT --run-id R``; the default is a free *loopback* port, so nothing is
reachable from outside unless asked), the scenario marks that controller ``attach = true``, and the controller
connects (``--connect tcp/MASTER:PORT --run R``). Deadlines include the network: every latency is measured at
the master, from the publication of the state to the arrival of the command.

:func:`tls_entries` returns Zenoh's ``transport/link/tls`` entries as ``{config path: value}``
(:func:`master_tls` and :func:`controller_tls` for the two roles) and :func:`remote_session_config` builds a
peer config like ``cosim.bus.session.session_config`` (no multicast scouting, only the named endpoints) that also
accepts ``tls/`` endpoints and applies the entries. Every key, certificates and the steps: docs/remote.md.
"""

from __future__ import annotations

import ipaddress
import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import zenoh

from cosim.config.errors import ConfigError

__all__ = ["TLS_PREFIX", "apply_entries", "check_remote_endpoint", "controller_tls", "is_loopback_endpoint",
           "load_tls_entries", "master_tls", "open_remote_session", "remote_session_config", "tls_entries",
           "write_tls_entries"]

#: Where zenoh 1.x keeps the TLS link settings.
TLS_PREFIX = "transport/link/tls"
_ENDPOINT = re.compile(r"(?P<proto>tcp|tls)/(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(?P<port>[0-9]{1,5})")
_KEYS = ("root_ca_certificate", "listen_certificate", "listen_private_key", "enable_mtls", "connect_certificate",
         "connect_private_key", "verify_name_on_connect", "close_link_on_expiration")


def check_remote_endpoint(endpoint: str, *, allow_port_zero: bool = False) -> str:
    """``endpoint`` if it is ``tcp/HOST:PORT`` or ``tls/HOST:PORT``; ValueError naming the problem otherwise."""
    m = _ENDPOINT.fullmatch(endpoint) if isinstance(endpoint, str) else None
    if m is None:
        raise ValueError(f"invalid endpoint {endpoint!r}: expected tcp/HOST:PORT or tls/HOST:PORT, "
                         "e.g. tls/master.lab:7447")
    port = int(m["port"])
    if not (0 if allow_port_zero else 1) <= port <= 65535:
        raise ValueError(f"invalid endpoint {endpoint!r}: port {port} out of range")
    return endpoint


def is_loopback_endpoint(endpoint: str) -> bool:
    """True if ``endpoint`` is reachable from this machine only (127.0.0.0/8, ::1, localhost)."""
    host = _ENDPOINT.fullmatch(check_remote_endpoint(endpoint, allow_port_zero=True))["host"]  # type: ignore[index]
    host = host.strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _file(value: str | Path | None, what: str) -> str | None:
    if value is None:
        return None
    p = Path(value)
    if not p.is_file():
        raise ConfigError("no such file (a PEM file is expected)", path=p, field=what)
    return str(p.resolve())


def tls_entries(*, root_ca_certificate: str | Path | None = None, listen_certificate: str | Path | None = None,
                listen_private_key: str | Path | None = None, enable_mtls: bool = False,
                connect_certificate: str | Path | None = None, connect_private_key: str | Path | None = None,
                verify_name_on_connect: bool = True,
                close_link_on_expiration: bool | None = None) -> dict[str, Any]:
    """The zenoh config entries for ``tls/`` endpoints, ``{"transport/link/tls/<key>": value}``.

    Files must exist (ConfigError naming the argument otherwise) and are given as absolute paths; a
    certificate needs its key and the other way round; mutual TLS needs the root CA (to check the client).
    """
    pairs = (("listen_certificate", listen_certificate, "listen_private_key", listen_private_key),
             ("connect_certificate", connect_certificate, "connect_private_key", connect_private_key))
    for cert_name, cert, key_name, key in pairs:
        if (cert is None) != (key is None):
            given, missing = (cert_name, key_name) if key is None else (key_name, cert_name)
            raise ConfigError(f"{given} needs {missing} too", field=missing)
    if enable_mtls and root_ca_certificate is None:
        raise ConfigError("mutual TLS needs the CA that signs the clients' certificates", field="root_ca_certificate")
    values: dict[str, Any] = {
        "root_ca_certificate": _file(root_ca_certificate, "root_ca_certificate"),
        "listen_certificate": _file(listen_certificate, "listen_certificate"),
        "listen_private_key": _file(listen_private_key, "listen_private_key"),
        "connect_certificate": _file(connect_certificate, "connect_certificate"),
        "connect_private_key": _file(connect_private_key, "connect_private_key"),
        "enable_mtls": bool(enable_mtls), "verify_name_on_connect": bool(verify_name_on_connect),
        "close_link_on_expiration": close_link_on_expiration,
    }
    return {f"{TLS_PREFIX}/{k}": v for k, v in values.items() if v is not None}


def master_tls(root_ca: str | Path | None, certificate: str | Path, private_key: str | Path,
               mutual: bool = False) -> dict[str, Any]:
    """The listening side (the master): its certificate and key; with ``mutual`` it demands client certificates
    signed by ``root_ca`` (and, as a peer, uses the same pair when it dials out)."""
    return tls_entries(root_ca_certificate=root_ca, listen_certificate=certificate, listen_private_key=private_key,
                       enable_mtls=mutual, connect_certificate=certificate if mutual else None,
                       connect_private_key=private_key if mutual else None)


def controller_tls(root_ca: str | Path, certificate: str | Path | None = None,
                   private_key: str | Path | None = None, verify_name: bool = True) -> dict[str, Any]:
    """The connecting side (a controller): the CA that signed the master's certificate, and for mutual TLS its
    own certificate and key."""
    return tls_entries(root_ca_certificate=root_ca, connect_certificate=certificate, connect_private_key=private_key,
                       enable_mtls=certificate is not None, verify_name_on_connect=verify_name)


def apply_entries(config: zenoh.Config, entries: Mapping[str, Any]) -> zenoh.Config:
    """Insert ``{path: value}`` into a zenoh config (zenoh rejects unknown keys: a typo fails here, loudly)."""
    for path, value in entries.items():
        config.insert_json5(path, json.dumps(value))
    return config


def remote_session_config(listen: Sequence[str] = (), connect: Sequence[str] = (),
                          tls: Mapping[str, Any] | None = None) -> zenoh.Config:
    """A peer config like ``cosim.bus.session.session_config`` (multicast scouting off, only these endpoints)
    that also takes ``tls/`` endpoints and the entries of :func:`tls_entries`."""
    if isinstance(listen, str) or isinstance(connect, str):
        raise TypeError("listen and connect are sequences of endpoints, not one string")
    listen = [check_remote_endpoint(e, allow_port_zero=True) for e in listen]
    connect = [check_remote_endpoint(e) for e in connect]
    if any(e.startswith("tls/") for e in [*listen, *connect]) and not tls:
        raise ValueError("tls/ endpoints need TLS settings (see cosim.bus.remote.tls_entries)")
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(listen))  # explicit: unset means every interface
    config.insert_json5("connect/endpoints", json.dumps(connect))
    return apply_entries(config, tls or {})


def open_remote_session(listen: Sequence[str] = (), connect: Sequence[str] = (),
                        tls: Mapping[str, Any] | None = None) -> zenoh.Session:
    return zenoh.open(remote_session_config(listen, connect, tls))


def write_tls_entries(path: str | Path, entries: Mapping[str, Any]) -> Path:
    """Save entries as a JSON object (what a ``--tls-config FILE`` option would read back)."""
    p = Path(path)
    p.write_text(json.dumps(dict(entries), indent=2, sort_keys=True) + "\n")
    return p


def load_tls_entries(path: str | Path) -> dict[str, Any]:
    """Read entries written by :func:`write_tls_entries`; ConfigError naming the file and key if malformed."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except OSError as err:
        raise ConfigError(f"cannot read file ({err.strerror or err})", path=p) from None
    except ValueError as err:
        raise ConfigError(f"not valid JSON ({err})", path=p) from None
    if not isinstance(data, dict):
        raise ConfigError("expected a JSON object of zenoh config entries", path=p)
    for key in data:
        name = key.removeprefix(f"{TLS_PREFIX}/")
        if not key.startswith(f"{TLS_PREFIX}/") or name not in _KEYS:
            raise ConfigError(f"unknown TLS setting (known: {', '.join(f'{TLS_PREFIX}/{k}' for k in _KEYS)})",
                              path=p, field=key)
    return data


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m cosim.bus.remote master|controller --ca … [--cert … --key …] [--mtls] -o FILE``: write the
    TLS entries of one side as JSON (for a ``--tls-config FILE`` option); bad input is one ``error:`` line, exit 2.
    """
    import argparse
    import sys

    parser = argparse.ArgumentParser(prog="python -m cosim.bus.remote", description=main.__doc__)
    parser.add_argument("role", choices=("master", "controller"))
    parser.add_argument("--ca", type=Path, help="root CA certificate (PEM)")
    parser.add_argument("--cert", type=Path, help="this side's certificate (PEM)")
    parser.add_argument("--key", type=Path, help="this side's private key (PEM)")
    parser.add_argument("--mtls", action="store_true", help="master: demand client certificates (mutual TLS)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="JSON file to write")
    args = parser.parse_args(argv)
    try:
        if args.role == "master":
            if args.cert is None or args.key is None:
                raise ConfigError("the master needs --cert and --key", field="--cert")
            entries = master_tls(args.ca, args.cert, args.key, mutual=args.mtls)
        else:
            if args.ca is None:
                raise ConfigError("a controller needs --ca (the CA that signed the master's certificate)",
                                  field="--ca")
            entries = controller_tls(args.ca, args.cert, args.key)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(write_tls_entries(args.output, entries))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
