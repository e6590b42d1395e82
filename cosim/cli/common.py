"""What several ``cosim`` commands read: the TLS settings file of a ``tls/`` endpoint (``--tls-config``)."""

from __future__ import annotations

from pathlib import Path


def tls_entries(path: Path | None) -> dict | None:
    """``--tls-config FILE`` read (ConfigError naming the file and key if malformed), or None without one."""
    from cosim.bus.remote import load_tls_entries

    return load_tls_entries(path) if path is not None else None
