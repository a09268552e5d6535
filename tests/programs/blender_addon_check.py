"""Blender side of the add-on test: install the zip, import each character with the stock glTF
importer, make its armature active, run ``bpy.ops.imurig.import_recording`` and dump the pose
bones' world matrices at every frame of the new action; then call the operator the ways that
must fail and keep the messages Blender reports.

    blender -b --factory-startup --python-exit-code 1 -P blender_addon_check.py -- SPEC OUT

``SPEC`` (JSON): ``{"zip": path, "jobs": [{"rig", "recording", "heading", "fps", "bones"}],
"errors": [{"recording", "rig" or null}]}``. ``OUT`` gets per job the action's name and
frame range, the scene's frame rate and end, and per bone the world matrices (row-major
4x4) at every frame, plus the rest heads of the bones; per error case the operator's result
or Blender's error text.
"""

import json
import sys

import bpy
import numpy

if not hasattr(numpy, "bool"):
    numpy.bool = bool  # Blender 3.4's glTF importer uses the alias NumPy 1.24 removed


def _reset():
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.preferences.addon_enable(module="imurig_blender")


def _import_rig(path):
    bpy.ops.import_scene.gltf(filepath=path)
    arms = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"]
    assert len(arms) == 1, f"expected one armature in {path}, found {len(arms)}"
    arm = arms[0]
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    bpy.context.view_layer.objects.active = arm
    arm.select_set(True)
    return arm


def _job(job):
    _reset()
    scene = bpy.context.scene
    scene.render.fps = job["fps"]
    scene.render.fps_base = 1.0
    scene.frame_start = 1
    scene.frame_end = 2
    arm = _import_rig(job["rig"])
    result = bpy.ops.imurig.import_recording(filepath=job["recording"], heading=job["heading"])
    action = arm.animation_data.action
    first, last = (int(round(v)) for v in action.frame_range)
    world = {b: [] for b in job["bones"]}
    for f in range(first, last + 1):
        scene.frame_set(f)
        for b in job["bones"]:
            m = arm.matrix_world @ arm.pose.bones[b].matrix
            world[b].append([list(r) for r in m])
    heads = {b: list(arm.matrix_world @ arm.data.bones[b].head_local) for b in job["bones"]}
    return {"result": sorted(result), "action": action.name, "first": first, "last": last,
            "frame_end": scene.frame_end, "world": world, "rest_heads": heads,
            "rotation_modes": sorted({arm.pose.bones[b].rotation_mode for b in job["bones"]})}


def _error(case):
    _reset()
    if case.get("rig"):
        _import_rig(case["rig"])
    try:
        r = bpy.ops.imurig.import_recording(filepath=case["recording"])
        return {"result": sorted(r)}
    except RuntimeError as e:  # an operator that reports an ERROR raises it with the text
        return {"error": str(e)}


def main():
    spec_path, out_path = sys.argv[sys.argv.index("--") + 1:]
    spec = json.load(open(spec_path, encoding="utf-8"))
    bpy.ops.preferences.addon_install(filepath=spec["zip"])
    bpy.ops.preferences.addon_enable(module="imurig_blender")
    out = {"jobs": [_job(j) for j in spec["jobs"]], "errors": [_error(c) for c in spec["errors"]],
           "menu": hasattr(bpy.types, "IMURIG_OT_import_recording")}
    json.dump(out, open(out_path, "w", encoding="utf-8"))


main()
