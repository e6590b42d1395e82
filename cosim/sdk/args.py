"""The controller process's command line: options, their checks and ``--params``, each problem one line."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any, NoReturn

from cosim.bus import credentials, keys
from cosim.bus.session import check_endpoint
from cosim.config.errors import ConfigError
from cosim.sdk.controller import Controller


class UsageError(Exception):
    """A bad command-line argument; printed as one ``error:`` line (argparse's own output is two)."""


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise UsageError(message)


def _name_arg(value: str) -> str:
    try:
        keys.check_name(value)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return value


def _endpoint_arg(value: str) -> str:
    try:
        return check_endpoint(value)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _positive_arg(value: str) -> float:
    try:
        x = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {value!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0 (got {value!r})")
    return x


def _priority_arg(value: str) -> int:
    try:
        prio = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {value!r}") from None
    if not 11 <= prio <= 99:
        raise argparse.ArgumentTypeError(f"must be 11..99 (got {prio})")
    return prio


def parser(cls: type[Controller]) -> Parser:
    p = Parser(prog=f"python -m {cls.__module__}", description=f"Controller process {cls.__name__}.")
    p.add_argument("--connect", action="append", required=True, type=_endpoint_arg, metavar="ENDPOINT",
                   help="master endpoint, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--run", required=True, type=_name_arg, metavar="RUN_ID", help="run id (key namespace)")
    p.add_argument("--name", default=cls.name, type=_name_arg, help=f"controller name (default {cls.name})")
    p.add_argument("--vehicle", type=Path, default=None, metavar="PATH",
                   help="vehicle file (default scenarios/vehicles/fiberthex.toml)")
    p.add_argument("--period", type=_positive_arg, default=0.004, metavar="S", help="control period (s)")
    p.add_argument("--params", default="{}", metavar="JSON", help="controller parameters, a JSON object")
    p.add_argument("--idle-timeout", type=_positive_arg, default=30.0, metavar="S",
                   help="exit 0 after this long without a state (default 30)")
    p.add_argument("--verbose", action="store_true", help="print start-up and exit summaries on stderr")
    p.add_argument("--rt-priority", type=_priority_arg, default=None, metavar="1-99",
                   help="SCHED_FIFO priority while active (standby: 10 lower), where permitted (cosim/scheduling.py)")
    p.add_argument("--role", choices=("active", "standby"), default=None,
                   help="with --rt-priority: take this role's priority and CPU before the first state (the master "
                        "passes the scenario's initial roles); without, the first state decides")
    p.add_argument("--tls-config", type=Path, default=None, metavar="FILE",
                   help="Zenoh TLS settings (JSON, `python -m cosim.bus.remote controller ...`) for tls/ endpoints")
    credentials.add_arguments(p)
    return p


def parse_params(text: str) -> dict[str, Any]:
    def no_constants(name: str) -> Any:
        raise ConfigError(f"{name} is not allowed in JSON", field="--params")

    try:
        params = json.loads(text, parse_constant=no_constants)
    except ValueError as err:
        raise ConfigError(f"not valid JSON ({err})", field="--params") from None
    if not isinstance(params, dict):
        raise ConfigError(f"must be a JSON object (got {type(params).__name__})", field="--params")
    return params

