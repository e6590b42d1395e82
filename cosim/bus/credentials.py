"""Per-run credentials and access control with Zenoh's own mechanisms (usrpwd authentication + ACL).

Any process that can reach a run's endpoint could otherwise join its key space and steer it. Each run therefore
gets fresh random passwords, one per participant (``master``, ``cli``, ``ctl-<controller>``); the master's
listener demands a valid user/password pair (a peer without one never gets a session) and its access-control
list lets each participant publish only its own keys (controller ``N``: ``cmd/N``, ``status/N``, ``alive/N``;
``cli``: control requests and status queries); everything else is dropped by Zenoh before our code sees it. The
ACL lives on the master, the one listener every other session connects to, so it also guards whatever the
master would forward between peers.

Secrets never appear on a command line or in an environment: a controller the master starts reads its own
entries from an inherited pipe (``--credentials-fd``); the dictionary, the CLI's entries and those of attached
controllers are 0600 files in the run's 0700 ``private/`` directory, removed when the run ends. The rules per
subject and key: docs/security.md.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import shutil
import stat
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cosim.bus import keys
from cosim.config.errors import ConfigError

#: Zenoh config paths of the user/password authentication.
USRPWD = "transport/auth/usrpwd"
CLI = "cli"
PRIVATE_DIR = "private"
#: Every message kind Zenoh's ACL filters (zenoh 1.x names).
_ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable", "liveliness_token",
                 "liveliness_query", "declare_liveliness_subscriber"]


class CredentialError(ConfigError):
    """A credentials file or descriptor that cannot be used; the message names it and says why."""


def controller_user(name: str) -> str:
    """The Zenoh user name of controller ``name`` (a prefix: no controller can pose as ``master`` or ``cli``)."""
    return f"ctl-{keys.check_name(name, 'controller name')}"


def auth_entries(user: str, password: str) -> dict[str, Any]:
    """Zenoh config entries that make a session authenticate as ``user``."""
    return {f"{USRPWD}/user": user, f"{USRPWD}/password": password}


@dataclass
class RunCredentials:
    """Fresh passwords for one run: the master, the owner's CLI and every controller of the scenario."""

    run_id: str
    controllers: list[str]
    passwords: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for user in [CLI, *(controller_user(c) for c in self.controllers)]:
            self.passwords.setdefault(user, secrets.token_urlsafe(32))

    def entries_for(self, user: str) -> dict[str, Any]:
        return auth_entries(user, self.passwords[user])

    def controller_entries(self, name: str) -> dict[str, Any]:
        return self.entries_for(controller_user(name))

    def acl(self) -> dict[str, Any]:
        """The master's access-control list (default deny; see the module doc)."""
        run = self.run_id
        rules: list[dict[str, Any]] = [
            _rule("egress", ["egress"], _ALL_MESSAGES, [f"{keys.PREFIX}/{run}/**"]),
            _rule("listen", ["ingress"], ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
                  [keys.state_key(run), keys.control_key(run), keys.alive_key(run, keys.MASTER)]),
            _rule("cli", ["ingress"], ["put", "query", "declare_subscriber"],
                  [keys.control_key(run), keys.status_key(run), keys.controller_status_wildcard(run)]),
        ]
        subjects = [{"id": CLI, "usernames": [CLI]}]
        policies = [{"rules": ["egress", "cli"], "subjects": [CLI]}]
        for name in self.controllers:
            user = controller_user(name)
            rules += [_rule(f"{user}-put", ["ingress"], ["put"],
                            [keys.cmd_key(run, name), keys.controller_status_key(run, name)]),
                      _rule(f"{user}-token", ["ingress"], ["liveliness_token"], [keys.alive_key(run, name)])]
            subjects.append({"id": user, "usernames": [user]})
            policies.append({"rules": ["egress", "listen", f"{user}-put", f"{user}-token"], "subjects": [user]})
        return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
                "policies": policies}

    def master_entries(self, private: Path) -> dict[str, Any]:
        """The master's entries: the dictionary of every other participant (a 0600 file) and the ACL."""
        dictionary = private / "usrpwd.txt"
        lines = "".join(f"{user}:{pw}\n" for user, pw in self.passwords.items())
        write_private(dictionary, lines)
        return {f"{USRPWD}/dictionary_file": str(dictionary), "access_control": self.acl()}

    def write_client_files(self, private: Path, attached: Iterable[str]) -> dict[str, Path]:
        """0600 files for the CLI and for every attached controller (copied to its host by the run's owner)."""
        files = {CLI: private / "cli.json"}
        files |= {name: private / f"{name}.json" for name in attached}
        for who, path in files.items():
            user = CLI if who == CLI else controller_user(who)
            write_private(path, json.dumps(self.entries_for(user)))
        return files


def _rule(rule_id: str, flows: list[str], messages: list[str], key_exprs: list[str]) -> dict[str, Any]:
    return {"id": rule_id, "permission": "allow", "flows": flows, "messages": messages, "key_exprs": key_exprs}


def make_private_dir(run_dir: Path) -> Path:
    """``run_dir/private`` with mode 0700 whatever the umask (created fresh: it must not exist yet)."""
    private = run_dir / PRIVATE_DIR
    private.mkdir(mode=0o700)
    private.chmod(0o700)
    return private


def write_private(path: Path, text: str) -> None:
    """Create ``path`` readable by its owner only (O_EXCL: never reuse a file someone else prepared)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)


def discard(run_dir: Path) -> None:
    """Remove the run's private directory (its passwords are useless after the run; no need to keep them)."""
    shutil.rmtree(run_dir / PRIVATE_DIR, ignore_errors=True)


def credential_pipe(entries: dict[str, Any]) -> int:
    """A pipe's read end holding ``entries`` as JSON, for a child to inherit (``pass_fds``); caller closes it."""
    data = json.dumps(entries).encode()
    read_fd, write_fd = os.pipe()
    try:
        if len(data) >= 4096:  # PIPE_BUF: the write must not block with nobody reading yet
            raise CredentialError("credential entries too large for a pipe")
        os.write(write_fd, data)
    finally:
        os.close(write_fd)
    return read_fd


def _check_entries(entries: Any, source: str) -> dict[str, Any]:
    wanted = {f"{USRPWD}/user", f"{USRPWD}/password"}
    if not isinstance(entries, dict) or set(entries) != wanted or not all(
            isinstance(v, str) and v for v in entries.values()):
        raise CredentialError(f"{source}: expected a JSON object with {sorted(wanted)} (strings)")
    return entries


def read_credentials_fd(fd: int) -> dict[str, Any]:
    """Read (and close) the entries a parent left in an inherited descriptor."""
    try:
        with os.fdopen(fd, "rb", closefd=True) as f:
            data = f.read(65536)
        return _check_entries(json.loads(data), f"--credentials-fd {fd}")
    except (OSError, ValueError) as exc:
        raise CredentialError(f"--credentials-fd {fd}: unreadable credentials ({exc})") from None


def load_credentials(path: Path) -> dict[str, Any]:
    """Entries from a credentials file, refused (like ssh does) unless it is ours and not readable by others."""
    try:
        st = path.stat()
        if not stat.S_ISREG(st.st_mode):
            raise CredentialError(f"{path}: not a regular file")
        if st.st_uid != os.getuid() or st.st_mode & 0o077:
            raise CredentialError(f"{path}: credentials must be owned by you with mode 0600 (chmod 600 {path})")
        return _check_entries(json.loads(path.read_text()), str(path))
    except OSError as exc:
        raise CredentialError(f"{path}: cannot read credentials ({exc.strerror})") from None
    except ValueError as exc:
        raise CredentialError(f"{path}: not JSON ({exc})") from None


def cli_entries(run_dir: Path) -> dict[str, Any] | None:
    """The owner's CLI entries of a running run, or None when the run has none (an older or finished run)."""
    path = run_dir / PRIVATE_DIR / "cli.json"
    return load_credentials(path) if path.exists() else None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The two ways a controller process receives its run's credentials."""
    parser.add_argument("--credentials-fd", type=int, default=None, metavar="FD",
                        help="read this run's Zenoh credentials from an inherited descriptor (set by the master)")
    parser.add_argument("--credentials", type=Path, default=None, metavar="FILE",
                        help="attached controller: its 0600 credentials file (RUN_DIR/private/NAME.json)")


def from_arguments(opts: argparse.Namespace) -> dict[str, Any] | None:
    """The entries named by ``--credentials-fd`` / ``--credentials`` (None: connect unauthenticated)."""
    if opts.credentials_fd is not None and opts.credentials is not None:
        raise CredentialError("give --credentials-fd or --credentials, not both")
    if opts.credentials_fd is not None:
        return read_credentials_fd(opts.credentials_fd)
    return load_credentials(opts.credentials) if opts.credentials is not None else None
