"""Lazy package namespaces (PEP 562): a name's module is imported on first use, not at start-up.

``import pcstrain`` must cost next to nothing (the command line's ``--help``, a worker
that only needs one module), while ``pcstrain.load_rig`` and ``pcstrain.render.maps``
keep working exactly as eager imports would.
"""
from __future__ import annotations

import importlib
import importlib.util
import sys
from typing import Callable


def attach(package: str, exports: dict[str, str]) -> tuple[Callable[[str], object], Callable[[], list[str]], list[str]]:
    """``__getattr__``, ``__dir__`` and ``__all__`` for a package whose names load on first use.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    exports : dict
        Public name -> the module (relative to ``package``) that defines it, or
        ``"module:attr"`` where the public name differs from the one in the module (a
        function named like its own module would be hidden by the submodule once imported).

    Returns
    -------
    getattr, dir, all
        To be bound as the package's ``__getattr__``, ``__dir__`` and ``__all__``. Besides the
        exports, any submodule (``pcstrain.render``) is reachable as an attribute.
    """
    names = sorted(exports)

    def __getattr__(name: str) -> object:
        if name in exports:
            module, _, attr = exports[name].partition(":")
            value = getattr(importlib.import_module(f"{package}.{module}"), attr or name)
        elif not name.startswith("_") and importlib.util.find_spec(f"{package}.{name}") is not None:
            value = importlib.import_module(f"{package}.{name}")
        else:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        setattr(sys.modules[package], name, value)  # later look-ups are plain attribute reads
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(names))

    return __getattr__, __dir__, names
