"""Provenance recorded in every run manifest: code commit, FMU hash, package versions, the NMPC's BLASFEO build."""

from __future__ import annotations

import hashlib
import platform
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

from cosim import blasfeo

_PACKAGES = ["cosim", "casadi", "fmpy", "eclipse-zenoh", "numpy", "pandas", "pyarrow", "pydantic", "torch",
             "gpytorch"]


def git_commit(cwd: Path) -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=cwd,
                               capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    return out.stdout.strip() + ("-dirty" if dirty else "")


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def provenance(fmu_path: Path) -> dict[str, Any]:
    versions: dict[str, str | None] = {}
    for p in _PACKAGES:
        try:
            versions[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            versions[p] = None
    return {
        "git_commit": git_commit(Path(__file__).resolve().parent),
        "fmu": {"path": str(fmu_path), "sha256": sha256(fmu_path)},
        "packages": versions, "python": platform.python_version(), "host": platform.node(),
        # what an NMPC in this environment links against ($COSIM_BLASFEO, the CPU, the cache)
        "nmpc_blasfeo": dict(zip(("build", "reason"), blasfeo.choice(), strict=True)),
    }
