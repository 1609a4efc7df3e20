"""Herding controllers behind one protocol (:mod:`jaxherd.controllers.protocol`), by name.

    from jaxherd import controllers
    controllers.names()                  # ('dual_stage', ...)
    controllers.get("dual_stage")        # a Controller
    controllers.get("my_module:MyHerder")  # imported and registered on first use
    controllers.register(my_controller)  # under my_controller.name

``"corrected"`` and ``"printed"`` (the ``controller`` of older specs) are aliases of
``dual_stage``: its variant is read from :attr:`jaxherd.types.Config.controller`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import inspect
import sys
from pathlib import Path

from jaxherd.controllers.protocol import (
    REPORT_FIELDS,
    Controller,
    Observation,
    Report,
    abstract_observation,
    check_controller,
    controller_key,
)
from jaxherd.validate import ConfigError

__all__ = ["Controller", "Observation", "REPORT_FIELDS", "Report", "abstract_observation", "alias_of",
           "check_controller", "controller_key", "get", "import_roots", "names", "register", "source_record"]

_REGISTRY: dict[str, Controller] = {}
_ALIASES = {"corrected": "dual_stage", "printed": "dual_stage"}


def register(controller: Controller, name: str | None = None) -> Controller:
    """Register ``controller`` under ``name`` (default ``controller.name``) and return it.

    Registering the same object again (a module imported twice) is not an error.

    Raises:
      ValueError: ``name`` is taken by another controller or is an alias, or
        ``controller`` is not a :class:`Controller`.
    """
    if not isinstance(controller, Controller):
        raise ValueError(f"controller: must be a jaxherd.controllers.Controller, "
                         f"got {type(controller).__name__}")
    name = controller.name if name is None else name
    if name in _ALIASES or ":" in name:
        raise ValueError(f"controller: the name {name!r} is reserved")
    if _REGISTRY.get(name, controller) is not controller:
        raise ValueError(f"controller: {name!r} is already registered (another controller has that name)")
    _REGISTRY[name] = controller
    return controller


def names() -> tuple:
    """The registered controllers' names, in registration order (import paths left out)."""
    _builtin()
    return tuple(name for name in _REGISTRY if ":" not in name)


def alias_of(name: str) -> str:
    """The registered name ``name`` stands for (``corrected`` and ``printed``: ``dual_stage``)."""
    return _ALIASES.get(name, name)


def _import(path: str) -> Controller:
    module_name, _, attr = path.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ConfigError(f"controller: cannot import {module_name!r} for {path!r} ({err})",
                          ("controller",)) from None
    controller = getattr(module, attr, None)
    if not isinstance(controller, Controller):
        raise ConfigError(f"controller: {path!r} is not a jaxherd.controllers.Controller "
                          f"({module_name} has no Controller named {attr!r})", ("controller",))
    return controller if controller.source else dataclasses.replace(controller, source=path)


def get(name: str) -> Controller:
    """The controller of ``name``: a registered name, an alias or an import path ``"module:attr"``.

    An import path imports ``module`` (a Ray worker does the same when it runs its
    chunk), takes its :class:`Controller` ``attr`` and registers it under the path
    (and under its name, if that is free).

    Raises:
      ConfigError: unknown name, unimportable path (one line, naming it).
    """
    _builtin()
    key = alias_of(name)
    if key in _REGISTRY:
        return _REGISTRY[key]
    if ":" in key:
        controller = _import(key)
        _REGISTRY[key] = controller
        if controller.name not in _REGISTRY:  # its parameters are <name>.<param>
            _REGISTRY[controller.name] = controller
        return controller
    raise ConfigError(f"controller: unknown controller {name!r}; registered: {', '.join(names())} "
                      f"(or an import path module:attr)", ("controller",))


def _builtin():
    if "dual_stage" not in _REGISTRY:
        from jaxherd.controllers import arc_drive, dual_stage, formation_only, pursuit
        register(dual_stage.DUAL_STAGE)
        register(pursuit.PURSUIT)
        register(arc_drive.ARC_DRIVE)
        register(formation_only.FORMATION_ONLY)


def _source_file(controller: Controller) -> Path:
    return Path(inspect.getsourcefile(controller.act)).resolve()


def source_record(name: str) -> dict:
    """What a sweep's manifest records of controller ``name``: its registered name, where it
    came from and the SHA-256 of the source file of its ``act``."""
    controller = get(name)
    path = _source_file(controller)
    return dict(name=controller.name, source=controller.source or controller.act.__module__,
                sha256=hashlib.sha256(path.read_bytes()).hexdigest())


def import_roots(names) -> list:
    """The directories the modules of the import-path controllers among ``names`` were
    imported from (the module ``pkg.mod`` of ``"pkg.mod:X"`` in ``ROOT/pkg/mod.py`` or
    ``ROOT/pkg/mod/__init__.py``: ``ROOT``), so that another process (a Ray worker) can
    import them too. The module named by the path, not the file of the controller's
    ``act``: a module may build its controller from functions defined elsewhere."""
    roots = []
    for name in names:
        path = alias_of(name)
        if ":" not in path:
            continue
        get(path)  # imports the module
        module_name = path.partition(":")[0]
        root = Path(inspect.getsourcefile(sys.modules[module_name])).resolve()
        for _ in range(module_name.count(".") + (2 if root.name == "__init__.py" else 1)):
            root = root.parent
        if str(root) not in roots:
            roots.append(str(root))
    return roots
