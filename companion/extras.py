"""The optional parts of the install (pyproject's extras): a clear line when one is missing, not a traceback."""

from __future__ import annotations

import importlib
from types import ModuleType


class MissingExtra(ImportError):
    """An optional dependency is not installed; ``str()`` says what needs it and how to install it."""


def require(module: str, extra: str, what: str) -> ModuleType:
    """Import ``module``, which ``what`` needs and the extra ``extra`` installs."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtra(f"{what} needs {module.split('.')[0]}, which is not installed: "
                           f"pip install 'companion-daa[{extra}]'") from exc
