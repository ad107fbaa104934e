"""Lazy attributes for packages whose exports pull in heavy dependencies (PEP 562)."""

from __future__ import annotations

import importlib
from typing import Callable, Mapping


def lazy_attributes(package: str, exports: Mapping[str, str], namespace: dict,
                    submodules: tuple[str, ...] = ()) -> tuple[Callable, Callable]:
    """(__getattr__, __dir__) for `package`: `exports` maps a name to the module defining
    it, imported on first access and then cached in `namespace` (the package's globals);
    `submodules` are imported on first access as attributes."""

    def __getattr__(name: str):
        if name in exports:
            value = getattr(importlib.import_module(exports[name]), name)
            namespace[name] = value
            return value
        if name in submodules:
            return importlib.import_module(f"{package}.{name}")
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__():
        return sorted(set(namespace) | set(exports) | set(submodules))

    return __getattr__, __dir__


def lazy_function(module: str, name: str) -> Callable:
    """A function that imports `module` on its first call and calls its `name`."""

    def call(*args, **kwargs):
        return getattr(importlib.import_module(module), name)(*args, **kwargs)

    call.__qualname__ = call.__name__ = f"{name} (from {module}, imported on first call)"
    return call
