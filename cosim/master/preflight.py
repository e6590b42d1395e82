"""Everything a run needs, checked before any process starts or any directory is created.

A scenario that loads (its vehicle and environment files validated by :mod:`cosim.scenario`) can still name a
controller module that does not exist, parameters it rejects, a model file that is missing or is not one, or
an output directory nobody can write. Found only after the master has created the run directory and started
the other controllers, that is a half-started run to clean up; here it is one line naming the file and field.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from cosim.bus.keys import check_name
from cosim.config.errors import ConfigError, format_validation_error
from cosim.scenario.schema import Scenario
from cosim.sdk.controller import Controller, ModelFileRef
from cosim.sdk.loading import controller_class


def preflight(scenario: Scenario, source: Path | None, out: Path, run_id: str | None) -> None:
    """Raise ConfigError (file and field) for the first thing that would stop the run once started."""
    for i, c in enumerate(scenario.controllers):
        where = f"controllers[{i}]"
        try:
            json.dumps(c.params, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"not representable as JSON ({exc})", path=source, field=f"{where}.params") from None
        if c.attach:
            continue  # started elsewhere; its module only documents what runs there
        cls = _controller_class(c.module, source, f"{where}.module")
        _check_params(cls, c.params, source, f"{where}.params")
        for ref in cls.model_files(c.params):  # the files the class says its params name
            _check_model_file(ref, scenario, source, f"{where}.params.{ref.field}")
    check_output(out, run_id)


def _controller_class(module: str, source: Path | None, field: str) -> type[Controller]:
    """The class the master would start (cosim.sdk.loading), its lookup errors located in the scenario."""
    try:
        return controller_class(module)
    except ConfigError as exc:
        raise ConfigError(exc.message, path=source, field=field) from None
    except Exception as exc:  # a broken controller file: still one line
        raise ConfigError(f"cannot import {module!r}: {type(exc).__name__}: {exc}", path=source, field=field) from None


def _check_params(cls: type[Controller], params: dict[str, Any], source: Path | None, field: str) -> None:
    """The controller's own parameter check, without building it (no solver generation, no model load)."""
    model: type[BaseModel] | None = getattr(cls, "params_model", None)
    check = getattr(cls, "check_params", None)
    try:
        if model is not None:
            model(**params)
        if callable(check):
            check(params)
    except ValidationError as exc:
        err = format_validation_error(None, exc, model)
        raise ConfigError(err.message, path=source, field=f"{field}.{err.field}" if err.field else field) from None
    except ConfigError as exc:
        sub = (exc.field or "").removeprefix("--params").lstrip(".")
        raise ConfigError(exc.message, path=source, field=f"{field}.{sub}" if sub else field) from None


def _check_model_file(ref: ModelFileRef, scenario: Scenario, source: Path | None, field: str) -> None:
    """One declared model file: it exists, and the controller's own check loads it for the scenario's vehicle."""
    if not ref.path.exists():
        raise ConfigError(f"model file {ref.path} not found (relative paths are from the directory cosim run is "
                          "started in)", path=source, field=field)
    try:
        ref.check(ref.path, scenario.vehicle_model)
    except ConfigError as exc:
        raise ConfigError(f"{exc}", path=source, field=field) from None


def check_output(out: Path, run_id: str | None) -> None:
    """``out`` (created if missing) must be a directory this user can write; the run directory must be new."""
    out = Path(out)
    if run_id is not None:
        check_name(run_id, "--run-id")
        if (out / run_id).exists():
            raise ConfigError(f"run directory {out / run_id} already exists (choose another --run-id)",
                              field="--run-id")
    existing = out
    while not existing.exists():
        if existing.parent == existing:
            break
        existing = existing.parent
    if existing.exists() and not existing.is_dir():
        raise ConfigError(f"{existing} is not a directory", path=out, field="--out")
    try:  # a real write (os.access says yes to root, and knows nothing of read-only mounts or /proc)
        fd, probe = tempfile.mkstemp(prefix=".cosim-write-check-", dir=existing)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigError(f"{existing} is not writable ({exc.strerror})", path=out, field="--out") from None
