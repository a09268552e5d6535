"""Importing this module fills :data:`imurig.formats.REGISTRY`: every module of this package
registers its readers and writers with one call at its end, and the raw readers reach
:func:`imurig.recording.read_recording` through the fusion registered here.

The package (``imurig/__init__.py``) installs :func:`load` as the registry's loader, so the
registry fills itself on first use and no model module imports io. A new format is one module
in this folder with its registration call; nothing here lists the modules.
"""

from __future__ import annotations

import importlib
import pkgutil

from .. import io as _package
from ..formats import REGISTRY
from ..fusion import fuse


def load() -> None:
    """Import every module of :mod:`imurig.io` (each registers itself)."""
    for m in sorted(pkgutil.iter_modules(_package.__path__), key=lambda m: m.name):
        if m.name != "registry":
            importlib.import_module(f"{_package.__name__}.{m.name}")


REGISTRY.set_fusion(fuse)
load()
