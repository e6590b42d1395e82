"""Find a controller by name at run time: a module (``controllers.geometric``) or a file path (``my/ctrl.py``).

A scenario, a timing workload or ``cosim hover`` names its controller; nothing under ``cosim/`` imports
``controllers/`` (the packages import one way), so the class is looked up here when it is needed. The class a
module stands for is the one :class:`~cosim.sdk.Controller` subclass it defines (a package: the one its
``__init__`` exposes); ``module:Class`` picks one where a module defines several.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

from cosim.config.errors import ConfigError
from cosim.sdk.controller import Controller


def is_file_target(target: str) -> bool:
    """Whether ``target`` names a controller file (``*.py``) rather than a dotted module."""
    return target.partition(":")[0].endswith(".py")


def _import_file(path: Path) -> ModuleType:
    if not path.is_file():
        raise ConfigError("controller file not found", path=path)
    name = f"cosim_controller_{abs(hash(str(path.resolve())))}"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ConfigError("cannot be imported as a Python module", path=path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses and pickling look the module up by name
    try:
        spec.loader.exec_module(module)
    except Exception as err:
        del sys.modules[name]
        raise ConfigError(f"could not be imported ({type(err).__name__}: {err})", path=path) from None
    return module


def _import(target: str) -> ModuleType:
    if is_file_target(target):
        return _import_file(Path(target))
    try:
        return importlib.import_module(target)
    except ImportError as err:
        raise ConfigError(f"cannot import {target!r} ({type(err).__name__}: {err})", field="module") from None


def controller_class(target: str) -> type[Controller]:
    """The controller class ``target`` names: ``module``, ``module:Class``, ``path.py`` or ``path.py:Class``."""
    where, _, attr = target.partition(":")
    module = _import(where)
    if attr:
        cls = getattr(module, attr, None)
        if not (isinstance(cls, type) and issubclass(cls, Controller)):
            raise ConfigError(f"{attr!r} in {where!r} is not a cosim.sdk.Controller subclass", field="module")
        return cls
    is_package = hasattr(module, "__path__")
    found = {c for c in vars(module).values() if isinstance(c, type) and issubclass(c, Controller)
             and c is not Controller and (is_package or c.__module__ == module.__name__)}
    if len(found) != 1:
        names = ", ".join(sorted(c.__name__ for c in found)) or "none"
        raise ConfigError(f"{where!r} must define exactly one cosim.sdk.Controller subclass (found: {names}); "
                          f"name one as '{where}:Class'", field="module")
    return found.pop()
