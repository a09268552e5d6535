"""Blender 3.4 side of the export checks: import files with the stock importers (default
options) and dump pose-bone world matrices at sampled times as JSON.

Run headless (``PATH=/usr/bin:/bin`` so Blender's Python finds Debian's numpy):

    blender -b --factory-startup --python-exit-code 1 -P blender_dump.py -- JOBS.json OUT.json

``JOBS.json`` is a list of ``{"file": path, "kind": "glb"|"bvh"|"fbx", "times": [s, ...],
"fps": frames per second of the BVH, "action": name of the glTF animation}``. ``OUT.json``
gets, per job, the armature object's world matrix and per bone the rest matrix (armature
space, ``bone.matrix_local``) and the pose matrix (armature space, ``pose_bone.matrix``) at
each time, all as 4x4 row-major lists. The comparison happens in the pytest test.

Traps of the programs handled here (see docs/programs.md): the BVH importer opens files with
mode ``"rU"``, which Python 3.11 rejects; the glTF importer still uses ``numpy.bool``.
"""

import builtins
import json
import sys

import bpy
import numpy

if not hasattr(numpy, "bool"):
    numpy.bool = bool  # the glTF importer's mesh code uses the removed alias


def _open_without_u(file, mode="r", *args, **kwargs):
    return builtins.open(file, mode.replace("U", ""), *args, **kwargs)


def _patch_bvh_open():
    import io_anim_bvh.import_bvh as imp

    imp.open = _open_without_u


def _reset():
    bpy.ops.wm.read_factory_settings(use_empty=True)


def _matrix(m):
    return [list(row) for row in m]


def _armature():
    arms = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"]
    if len(arms) != 1:
        raise RuntimeError(f"expected one armature, found {len(arms)}")
    return arms[0]


def _use_action(arm, name):
    """Play the glTF animation ``name`` alone on the armature (the importer puts the others
    on NLA tracks; mute them)."""
    acts = [a for a in bpy.data.actions if a.name == name or a.name.startswith(name + "_")]
    if not acts:
        raise RuntimeError(f"no action {name!r}; actions: {[a.name for a in bpy.data.actions]}")
    ad = arm.animation_data or arm.animation_data_create()
    for tr in ad.nla_tracks:
        tr.mute = True
    ad.action = acts[0]


def run_job(job):
    _reset()
    scene = bpy.context.scene
    if job["kind"] == "bvh":
        _patch_bvh_open()
        bpy.ops.import_anim.bvh(filepath=job["file"])
        frame_of = [1.0 + t * job["fps"] for t in job["times"]]  # frame_start=1, 1 key/frame
    elif job["kind"] == "fbx":
        bpy.ops.import_scene.fbx(filepath=job["file"])  # sets the scene fps from the file
        start = bpy.context.scene.frame_start
        fps = scene.render.fps / scene.render.fps_base
        frame_of = [start + t * fps for t in job["times"]]
    else:
        scene.render.fps = 24  # the importer keys at time x scene fps
        scene.render.fps_base = 1.0
        bpy.ops.import_scene.gltf(filepath=job["file"])
        frame_of = [t * scene.render.fps / scene.render.fps_base for t in job["times"]]
    arm = _armature()
    if job["kind"] == "glb":
        _use_action(arm, job["action"])
    out = {"armature_world": _matrix(arm.matrix_world), "rest": {}, "pose": {},
           "bones": [b.name for b in arm.data.bones]}
    for b in arm.data.bones:
        out["rest"][b.name] = _matrix(b.matrix_local)
        out["pose"][b.name] = []
    for f in frame_of:
        whole = int(numpy.floor(f))
        scene.frame_set(whole, subframe=f - whole)
        bpy.context.view_layer.update()
        for pb in arm.pose.bones:
            out["pose"][pb.name].append(_matrix(pb.matrix))  # head position in its column 3
    out["frames"] = frame_of
    return out


def main():
    argv = sys.argv[sys.argv.index("--") + 1:]
    jobs_path, out_path = argv[0], argv[1]
    with open(jobs_path) as f:
        jobs = json.load(f)
    results = []
    for job in jobs:
        try:
            results.append({"ok": True, **run_job(job)})
        except Exception as e:  # reported per file; the test fails on it with the message
            results.append({"ok": False, "error": f"{type(e).__name__}: {e}"})
    with open(out_path, "w") as f:
        json.dump(results, f)


main()
