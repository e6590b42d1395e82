"""Find a controller class by name at run time: a module (``controllers.geometric``) or a file (``my/ctrl.py``).

A scenario, the in-process fleet, a timing workload or ``cosim hover`` names its controller; nothing under
``cosim/`` imports ``controllers/`` (the packages import one way), so the class is looked up here. The class a
module or file stands for is the one it serves, ``run_controller(<class>)``, read from its source without
running it (a package: its ``__main__``, which is never imported); ``module:Class`` names one directly.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

from cosim.config.errors import ConfigError
from cosim.sdk.controller import Controller


def _run_target(source: str, where: str) -> tuple[str, str | None]:
    """The name passed to ``run_controller(...)`` in a module's source and the module it is imported from."""
    tree = ast.parse(source)
    name = next((n.args[0].id for n in ast.walk(tree) if isinstance(n, ast.Call) and n.args
                 and isinstance(n.func, ast.Name | ast.Attribute) and getattr(n.func, "id", getattr(
                     n.func, "attr", "")) == "run_controller" and isinstance(n.args[0], ast.Name)), None)
    if name is None:
        raise ConfigError(f"{where}: no run_controller(<class>) call found; name one as '{where}:Class'",
                          field="module")
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and any(
                (a.asname or a.name) == name for a in node.names):
            return name, node.module
    return name, None


def _import_file(path: Path) -> ModuleType:
    """Import a controller file under a private name (its ``if __name__ == "__main__"`` guard stays closed)."""
    if not path.is_file():
        raise ConfigError("controller file not found", path=path)
    name = f"cosim_controller_{path.stem}_{abs(hash(str(path.resolve())))}"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ConfigError("cannot be imported as a Python module", path=path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses and pydantic look a class's module up by name
    try:
        spec.loader.exec_module(module)
    except Exception as err:
        del sys.modules[name]
        raise ConfigError(f"could not be imported ({type(err).__name__}: {err})", path=path) from None
    return module


def _import(module: str) -> ModuleType:
    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise ConfigError(f"controller module {module!r} not found ({err})", field="module") from None


def _served(where: str) -> tuple[ModuleType | None, str, str | None]:
    """(the module if it may be imported, the served class's name, the module it is imported from)."""
    if where.endswith(".py"):
        module = _import_file(Path(where))
        return (module, *_run_target(Path(where).read_text(), where))
    try:
        spec = importlib.util.find_spec(where)
        main = importlib.util.find_spec(where + ".__main__") if spec and spec.submodule_search_locations else spec
    except (ImportError, ValueError) as err:
        raise ConfigError(f"controller module {where!r} not found ({err})", field="module") from None
    if main is None or main.origin is None:
        raise ConfigError(f"controller module {where!r} not found", field="module")
    imported = _import(where) if main is spec else None  # never import a __main__
    return (imported, *_run_target(Path(main.origin).read_text(), where))


def controller_class(target: str) -> type[Controller]:
    """The class ``target`` names: ``module`` or ``path.py`` (what it serves), ``module:Class``, ``path.py:Class``."""
    where, _, attr = target.partition(":")
    holder: ModuleType | None
    if attr:
        holder = _import_file(Path(where)) if where.endswith(".py") else _import(where)
        name = attr
    else:
        module, name, origin = _served(where)
        holder = _import(origin) if origin is not None and (module is None or not hasattr(module, name)) else module
    cls = getattr(holder, name, None)
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise ConfigError(f"{where}: {name} is not a cosim.sdk.Controller subclass", field="module")
    return cls
