"""A package's names imported from their modules on first use (PEP 562), so that
importing the package, or one module of it, runs no other module."""

from __future__ import annotations

import importlib
import sys


def lazy_names(package: str, api: dict, submodules: tuple = ()):
    """The module-level ``__getattr__`` and ``__dir__`` of ``package``.

    Args:
      package: the package's ``__name__``.
      api: module path -> the names it gives the package.
      submodules: submodule names that ``package.NAME`` imports.

    Returns:
      ``(module_of, __getattr__, __dir__)``: ``module_of`` maps every name of
      ``api`` to its module; ``__getattr__`` imports a name's module on first
      use and keeps the name in the package (later look-ups skip it).
    """
    module_of = {name: module for module, names in api.items() for name in names}

    def __getattr__(name):
        if name in submodules:
            return importlib.import_module(f"{package}.{name}")
        module = module_of.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__():
        return sorted({*vars(sys.modules[package]), *module_of})

    return module_of, __getattr__, __dir__
