"""imurig: calibration-free retargeting of body-worn IMU recordings onto any character rig.

Quick start::

    import imurig
    rec = imurig.read_recording("walk.csv")
    rig = imurig.load_rig("character.glb")
    anim = imurig.retarget(rec, rig)
    anim.save("walk.glb")

Heavy modules are imported on first use so that ``import imurig`` stays fast.
"""

from __future__ import annotations

import importlib

from . import formats as _formats

__version__ = "0.1.0"

_LAZY = {
    "read_recording": ("imurig.recording", "read_recording"),
    "Recording": ("imurig.recording", "Recording"),
    "load_rig": ("imurig.rigs", "load_rig"),
    "builtin_rig": ("imurig.rigs", "builtin_rig"),
    "retarget": ("imurig.mapping", "retarget"),
    "Animation": ("imurig.animation", "Animation"),
    "Skeleton": ("imurig.skeleton", "Skeleton"),
    "ImuRigError": ("imurig.errors", "ImuRigError"),
}

__all__ = sorted(_LAZY) + ["__version__"]


def _load_formats() -> None:
    # The model dispatches through imurig.formats and knows no io module: the package, which
    # sits above every layer, tells the registry how to fill itself on first use.
    from .io import registry  # noqa: F401  (importing it registers every reader and writer)
    from .live import recorder  # noqa: F401  (the live session file's reader)


_formats.REGISTRY.loader = _load_formats


def __getattr__(name: str):
    try:
        module, attr = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'imurig' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value
