"""VRM characters (.vrm, VRM 0.x and 1.0) with an animation added.

A .vrm is a GLB whose JSON carries the VRM extension (``VRM`` for 0.x, ``VRMC_vrm`` and its
companions ``VRMC_springBone``, ``VRMC_node_constraint``, ``VRMC_materials_mtoon`` for 1.0).
:func:`write_vrm` writes it as :func:`imurig.io.gltf.write_glb` writes any glTF rig: a copy of
the character's own file with one animation added, so the extension (meta and licence,
humanoid, expressions, look-at, first person, spring bones, materials) and every buffer it
points into are kept as they were. Only a rig read from a VRM file can become one: a VRM
needs that extension, which imurig does not invent.
"""

from __future__ import annotations

from pathlib import Path

from ..animation import Animation
from ..errors import ImuRigError
from ..formats import REGISTRY
from .gltf import write_glb

VERSIONS = ("0.x", "1.0")


def vrm_version(skeleton) -> str | None:
    """``"0.x"`` or ``"1.0"`` for a rig read from a VRM file, else None."""
    v = skeleton.source.vrm
    return v if v in VERSIONS else None


def check_vrm_rig(skeleton, path) -> None:
    """:class:`ImuRigError` with the fix when ``skeleton`` was not read from a VRM file."""
    if vrm_version(skeleton) is not None:
        return
    src = skeleton.source.path
    what = f"{Path(src).name} is not a VRM character" if src else \
        f"rig {skeleton.name!r} is not a VRM character"
    raise ImuRigError(f"cannot write {Path(path).name}: {what} (it has no VRM extension with "
                      "the meta, licence and humanoid a VRM needs)", file=path,
                      expected="a rig loaded from a .vrm file (VRM 0.x or 1.0)",
                      fix="write .glb (any rig) or .vrma (a VRM Animation, which VRM apps play "
                          "on any VRM), or give --rig a .vrm character")


def write_vrm(anim: Animation, path, **options) -> Path:
    """Write ``anim`` into a copy of its VRM character (options as :func:`write_glb`);
    :class:`ImuRigError` with the fix when the rig is not a VRM (:func:`check_vrm_rig`)."""
    check_vrm_rig(anim.skeleton, path)
    return write_glb(anim, path, **options)


REGISTRY.add_writer("vrm", write_vrm, extensions=(".vrm",),
                    describe="VRM character (0.x or 1.0, from a .vrm rig)")
