"""Names of a package that load their module on first use (PEP 562).

A package's ``__init__`` re-exports its API, but importing every module up front costs a
process that needs one of them (``skyrelay plan`` does not need pymavlink; the fleet does
not need the PSO): seconds per process, and a SIL run starts three.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_getattr(
    package: str, names: Mapping[str, str | tuple[str, str]], namespace: dict[str, Any]
) -> Callable[[str], Any]:
    """A module ``__getattr__`` for ``names``: name -> module (the attribute of the same
    name) or (module, attribute). A loaded name is stored in ``namespace`` (the package's
    globals), so that the next lookup is a plain one."""

    def module_getattr(name: str) -> Any:
        where = names.get(name)
        if where is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module, attribute = (where, name) if isinstance(where, str) else where
        value = getattr(importlib.import_module(module), attribute)
        namespace[name] = value
        return value

    return module_getattr
