"""Quality governors. Each module defines one `Governor` subclass; importing registers it."""

import importlib
import pkgutil

from governors.base import REGISTRY, Governor, GovernorContext, Prior

for _mod in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_mod.name}")

__all__ = ["REGISTRY", "Governor", "GovernorContext", "Prior"]
