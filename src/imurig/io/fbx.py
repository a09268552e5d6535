"""FBX output through Blender (optional): :func:`write_fbx`.

imurig writes the animation as GLB (:func:`imurig.io.gltf.write_glb`), then a headless
Blender (``blender`` on PATH, e.g. Debian's 3.4 with ``python3-numpy``) imports it with its
stock glTF importer and writes FBX with its stock exporter, baking only imurig's clip. Axis
conversion is Blender's (glTF +Y up -> Blender +Z up -> FBX, its defaults: -Z forward, Y up).
Without Blender an :class:`ImuRigError` says how to get it or which formats need nothing.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from ..errors import ImuRigError
from ..formats import REGISTRY
from .atomic import atomic_path

TIMEOUT_S = 600

# Runs inside Blender: argv after "--" is GLB, FBX, clip name, frames per second.
_SCRIPT = r'''
import sys
import bpy
import numpy
if not hasattr(numpy, "bool"):
    numpy.bool = bool  # Blender 3.4's glTF importer still uses the removed alias
glb, fbx, clip, fps = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.render.fps, scene.render.fps_base = max(1, round(float(fps))), 1.0
bpy.ops.import_scene.gltf(filepath=glb)
arms = [o for o in scene.objects if o.type == "ARMATURE"]
acts = [a for a in bpy.data.actions if a.name == clip or a.name.startswith(clip + "_")]
if len(arms) != 1 or not acts:
    raise SystemExit(f"imported {len(arms)} armatures, actions {[a.name for a in acts]}")
ad = arms[0].animation_data or arms[0].animation_data_create()
for track in list(ad.nla_tracks):
    ad.nla_tracks.remove(track)
ad.action = acts[0]
start, end = acts[0].frame_range
scene.frame_start, scene.frame_end = int(start), int(round(end))
bpy.ops.export_scene.fbx(filepath=fbx, bake_anim=True, bake_anim_use_all_actions=False,
                         bake_anim_use_nla_strips=False, bake_anim_simplify_factor=0.0,
                         add_leaf_bones=False)
'''


def find_blender() -> str:
    """Path of the ``blender`` executable on PATH, or :class:`ImuRigError`."""
    exe = shutil.which("blender")
    if exe is None:
        raise ImuRigError(
            "FBX output needs Blender, and `blender` is not on PATH",
            expected="a Blender executable (3.4 or later) on PATH",
            fix="install Blender (Debian/Ubuntu: apt-get install blender python3-numpy), or "
                "write .glb or .bvh instead, which need nothing else")
    return exe


def blender_env(exe: str) -> dict:
    """Environment for a headless Blender: its own directory and the system's first on PATH
    (a venv or pyenv interpreter first on PATH makes its embedded Python import the wrong
    packages), and no PYTHONPATH/PYTHONHOME."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["PATH"] = os.pathsep.join([str(Path(exe).resolve().parent), "/usr/bin", "/bin"])
    return env


def write_fbx(anim, path, *, name: str = "imurig") -> Path:
    """Write ``anim`` (an :class:`~imurig.animation.Animation`) as FBX through Blender.

    The rig's meshes come along when the rig was read from glTF (the GLB export keeps them);
    the clip is called ``name``. Raises :class:`ImuRigError` without Blender or when Blender
    fails (its last output lines included).
    """
    from .gltf import write_glb

    exe = find_blender()
    path = Path(path)
    with tempfile.TemporaryDirectory(prefix="imurig-fbx-") as tmp:
        glb = write_glb(anim, Path(tmp) / "anim.glb", name=name)
        script = Path(tmp) / "to_fbx.py"
        script.write_text(_SCRIPT, encoding="utf-8")
        out = Path(tmp) / "anim.fbx"
        cmd = [exe, "-b", "--factory-startup", "--python-exit-code", "1", "-P", str(script),
               "--", str(glb), str(out), name, f"{anim.fps:.6f}"]
        try:
            r = subprocess.run(cmd, env=blender_env(exe), capture_output=True, text=True,
                               timeout=TIMEOUT_S, cwd=tmp)
        except subprocess.TimeoutExpired:
            raise ImuRigError(f"Blender took longer than {TIMEOUT_S} s to write the FBX",
                              file=path, fix="write .glb and convert it yourself") from None
        if r.returncode != 0 or not out.exists():
            tail = "\n".join((r.stdout + r.stderr).strip().splitlines()[-8:])
            raise ImuRigError(f"Blender could not write the FBX (exit {r.returncode}):\n{tail}",
                              file=path, fix="write .glb instead, or check the Blender install")
        with atomic_path(path) as tmp_out:
            shutil.copyfile(out, tmp_out)
    return path


REGISTRY.add_writer("fbx", write_fbx, extensions=(".fbx",), describe="FBX through Blender")
