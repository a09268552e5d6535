"""imurig for Blender: File > Import > IMU recording (imurig).

Puts a body-worn IMU recording on the active armature as a new action, at the scene's frame
rate: the armature the user already has. The operator is
``bpy.ops.imurig.import_recording(filepath=..., heading=..., tpose=..., map=...)``.

How: the armature and its skinned meshes are exported to a temporary GLB (Blender's glTF
exporter: the rig as imurig reads any character), ``imurig retarget REC --rig rig.glb -o
motion.bvh --resample FPS`` maps the recording onto it, and the BVH's channels, each joint's
world rotation since rest relative to its parent's (imurig's BVH writer), are turned into
pose-bone rotations of the same bones:

    q_pose = R_rest* ⊗ (Δ_parent* ⊗ Δ_bone) ⊗ R_rest

with ``R_rest`` the bone's rest rotation in armature space (``bone.matrix_local``) and the
world deltas brought from the file's axes (Y up) into armature space. The root bone's
location follows the BVH's root position (root motion).

imurig runs as a subprocess, found through this add-on's preferences, else the
``IMURIG_EXECUTABLE`` environment variable, else ``imurig`` on PATH. Its stages show in the
status bar; its error message appears in Blender's report.
"""

bl_info = {
    "name": "imurig: IMU recording import",
    "author": "imurig",
    "version": (1, 0, 0),
    "blender": (3, 4, 0),
    "location": "File > Import > IMU recording (imurig)",
    "description": "Retarget a body-worn IMU recording onto the active armature as an action",
    "doc_url": "https://pypi.org/project/imurig/",
    "category": "Import-Export",
}

import os  # noqa: E402  (bl_info first: Blender reads it without running the module)
import queue  # noqa: E402
import shlex  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
from pathlib import Path  # noqa: E402

import bpy  # noqa: E402
import numpy as np  # noqa: E402
from bpy.props import StringProperty  # noqa: E402
from bpy_extras.io_utils import ImportHelper  # noqa: E402

ENV_EXECUTABLE = "IMURIG_EXECUTABLE"
# the BVH file's axes (glTF's: x left, y up, z forward) -> Blender's (x left, y back, z up):
# Blender's glTF exporter writes Blender's (x, y, z) as (x, z, -y), this is its inverse
FILE_TO_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
AXIS = {"X": 0, "Y": 1, "Z": 2}
# keys every frame, so between frames the curves are straight lines (no Bézier overshoot)
LINEAR = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["LINEAR"].value


class ImurigFailed(Exception):
    """imurig exited with an error: its message, for Blender's report."""


# -- quaternions (w, x, y, z), numpy, vectorised over frames -----------------------------------
def _qmul(a, b):
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack((aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw), axis=-1)


def _qconj(q):
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _qaxis(axis: int, deg):
    half = np.deg2rad(np.asarray(deg, float)) / 2
    q = np.zeros(half.shape + (4,))
    q[..., 0] = np.cos(half)
    q[..., 1 + axis] = np.sin(half)
    return q


def _qmatrix(m) -> np.ndarray:
    """(w, x, y, z) of a 3x3 rotation matrix (orthonormalised first)."""
    u, _, vt = np.linalg.svd(np.asarray(m, float))
    r = u @ vt
    w = np.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = np.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2
    y = np.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2
    z = np.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2
    x = np.copysign(x, r[2, 1] - r[1, 2])
    y = np.copysign(y, r[0, 2] - r[2, 0])
    z = np.copysign(z, r[1, 0] - r[0, 1])
    q = np.array([w, x, y, z])
    return q / np.linalg.norm(q)


def _continuous(q):
    """Flip signs so that neighbouring frames lie in the same hemisphere (smooth curves)."""
    q = q.copy()
    for k in range(1, len(q)):
        if np.dot(q[k], q[k - 1]) < 0:
            q[k] = -q[k]
    return q


# -- the BVH imurig writes -----------------------------------------------------------------------
def read_bvh(path):
    """(names, parents, channels per joint, frame time, motion (N, C)) of imurig's BVH."""
    tokens = Path(path).read_text(encoding="utf-8").split()
    names, parents, channels, stack = [], [], [], []
    i = 0
    while tokens[i] != "MOTION":
        t = tokens[i]
        if t in ("ROOT", "JOINT"):
            names.append(tokens[i + 1])
            parents.append(stack[-1] if stack else -1)
            i += 2
        elif t == "End":  # End Site { OFFSET x y z }
            depth = 0
            while True:
                i += 1
                if tokens[i] == "{":
                    depth += 1
                elif tokens[i] == "}":
                    depth -= 1
                    if depth == 0:
                        break
            i += 1
        elif t == "{":
            stack.append(len(names) - 1)
            i += 1
        elif t == "}":
            stack.pop()
            i += 1
        elif t == "CHANNELS":
            n = int(tokens[i + 1])
            channels.append(tokens[i + 2:i + 2 + n])
            i += 2 + n
        else:
            i += 1
    n_frames = int(tokens[i + 2])
    frame_time = float(tokens[i + 5])
    values = np.array(tokens[i + 6:], dtype=float)
    motion = values.reshape(n_frames, -1)
    return names, parents, channels, frame_time, motion


def joint_motion(channels, motion):
    """Per joint: rotation (N, 4) from its Euler channels (intrinsic, in the order listed) and,
    for joints with position channels, the position (N, 3)."""
    col, rot, pos = 0, [], []
    for chans in channels:
        q = np.tile([1.0, 0.0, 0.0, 0.0], (motion.shape[0], 1))
        p = np.zeros((motion.shape[0], 3))
        has_pos = False
        for c in chans:
            axis, kind = AXIS[c[0].upper()], c[1:].lower()
            if kind == "rotation":
                q = _qmul(q, _qaxis(axis, motion[:, col]))
            else:
                p[:, axis] = motion[:, col]
                has_pos = True
            col += 1
        rot.append(q)
        pos.append(p if has_pos else None)
    return rot, pos


# -- finding and running imurig ------------------------------------------------------------------
def find_imurig(context) -> str:
    prefs = context.preferences.addons.get(__package__ or __name__)
    given = getattr(prefs.preferences, "executable", "") if prefs else ""
    for cand in (bpy.path.abspath(given) if given else "", os.environ.get(ENV_EXECUTABLE, "")):
        if cand:
            if Path(cand).is_file() and os.access(cand, os.X_OK):
                return cand
            raise ImurigFailed(f"imurig not found at {cand!r}: set the path to the imurig "
                               "command in the add-on's preferences (Edit > Preferences > "
                               "Add-ons > imurig), or fix $IMURIG_EXECUTABLE")
    found = shutil.which("imurig")
    if found:
        return found
    raise ImurigFailed("imurig not found: install it (pip install imurig) and set the path to "
                       "the imurig command in the add-on's preferences, or $IMURIG_EXECUTABLE")


def _child_env() -> dict:
    env = dict(os.environ)
    for key in ("PYTHONHOME", "PYTHONPATH"):  # Blender's own Python must not leak into imurig's
        env.pop(key, None)
    env["IMURIG_PROGRESS"] = "lines"
    return env


def _skinned_meshes(arm):
    return [o for o in bpy.data.objects if o.type == "MESH" and any(
        m.type == "ARMATURE" and m.object == arm for m in o.modifiers)]


def export_rig(context, arm, path: Path) -> None:
    """The armature and its skinned meshes as a GLB (selection and mode restored after)."""
    meshes = _skinned_meshes(arm)
    if not meshes:
        raise ImurigFailed(f"armature {arm.name!r} skins no mesh: imurig reads a rig from a "
                           "skinned character; parent a mesh to it with an Armature modifier")
    import numpy

    if not hasattr(numpy, "bool"):
        numpy.bool = bool  # Blender 3.4's glTF add-on uses the alias NumPy 1.24 removed
    view_layer = context.view_layer
    selected = [o for o in view_layer.objects if o.select_get()]
    active = view_layer.objects.active
    mode = arm.mode
    if mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    try:
        for o in selected:
            o.select_set(False)
        for o in [arm, *meshes]:
            o.select_set(True)
        view_layer.objects.active = arm
        bpy.ops.export_scene.gltf(filepath=str(path), export_format="GLB", use_selection=True,
                                  export_animations=False)
    finally:
        for o in [arm, *meshes]:
            o.select_set(False)
        for o in selected:
            o.select_set(True)
        view_layer.objects.active = active
        if mode != "OBJECT":
            bpy.ops.object.mode_set(mode=mode)


def retarget_command(exe, recording, rig, out, fps, *, heading="", tpose="", map="",
                     options="") -> list[str]:
    cmd = [exe, "retarget", str(recording), "--rig", str(rig), "-o", str(out),
           "--bvh-names", "keep", "--resample", f"{fps:.10g}"]
    if heading:
        cmd += ["--heading", heading]
    if tpose:
        cmd += ["--tpose", tpose]
    if map:
        cmd += ["--map", bpy.path.abspath(map)]
    return cmd + shlex.split(options)


class Run:
    """imurig as a subprocess; its progress lines (``IMURIG_PROGRESS=lines``) and messages are
    read by a thread, so the caller can poll without blocking."""

    def __init__(self, cmd):
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, env=_child_env())
        self.lines: queue.Queue = queue.Queue()
        self.stderr: list[str] = []
        self.stdout: list[str] = []
        self._threads = [threading.Thread(target=self._read, args=(self.proc.stderr, True),
                                          daemon=True),
                         threading.Thread(target=self._read, args=(self.proc.stdout, False),
                                          daemon=True)]
        for t in self._threads:
            t.start()

    def _read(self, stream, is_err):
        for line in stream:
            line = line.rstrip("\n")
            (self.stderr if is_err else self.stdout).append(line)
            if is_err and line.startswith("imurig-progress "):
                self.lines.put(line[len("imurig-progress "):])

    def done(self) -> bool:
        return self.proc.poll() is not None

    def finish(self) -> None:
        self.proc.wait()
        for t in self._threads:
            t.join(timeout=10)
        if self.proc.returncode != 0:
            msg = [ln for ln in self.stderr if not ln.startswith("imurig-progress ")]
            text = "\n".join(msg).strip() or f"imurig exited with code {self.proc.returncode}"
            raise ImurigFailed(text)


# -- the action -------------------------------------------------------------------------------
def apply_bvh(context, arm, bvh_path: Path, name: str):
    """A new action on ``arm`` from imurig's BVH of the same bones; returns (action, frames)."""
    names, parents, channels, frame_time, motion = read_bvh(bvh_path)
    rot, pos = joint_motion(channels, motion)
    N = motion.shape[0]
    by_file_name = {"_".join(b.name.split()): b for b in arm.pose.bones}
    A = np.array(arm.matrix_world)
    A3 = A[:3, :3]
    scale = np.linalg.norm(A3, axis=0)
    # the file's axes -> armature space, rotations: K = rot(A)^-1 · C_blender<-file
    K = _qmatrix((A3 / scale).T @ FILE_TO_BLENDER)
    scene = context.scene
    start = scene.frame_start
    frames = start + np.arange(N, dtype=float)
    action = bpy.data.actions.new(name)
    if arm.animation_data is None:
        arm.animation_data_create()
    arm.animation_data.action = action
    keyed = 0
    for j, fname in enumerate(names):
        pb = by_file_name.get(fname)
        if pb is None:
            continue
        R = _qmatrix(np.array(pb.bone.matrix_local)[:3, :3])
        P = _qmul(_qconj(R), K)
        q = _continuous(_qmul(_qmul(P[None], rot[j]), _qconj(P)[None]))
        pb.rotation_mode = "QUATERNION"
        path = f'pose.bones["{bpy.utils.escape_identifier(pb.name)}"]'
        _fcurves(action, path + ".rotation_quaternion", pb.name, frames, q)
        if parents[j] < 0 and pos[j] is not None and pb.parent is None:
            # head in armature space from the file's world position, then in the bone's frame
            p_world = pos[j] @ FILE_TO_BLENDER.T  # file axes -> Blender world
            p_arm = (p_world - A[:3, 3]) @ np.linalg.inv(A3).T
            rest = np.array(pb.bone.matrix_local)
            loc = (p_arm - rest[:3, 3]) @ rest[:3, :3]  # R_rest^T (p - head): R_rest orthonormal
            _fcurves(action, path + ".location", pb.name, frames, loc)
        keyed += 1
    if keyed == 0:
        raise ImurigFailed("none of the file's joints is a bone of the armature")
    if scene.frame_end < frames[-1]:
        scene.frame_end = int(frames[-1])
    return action, N


def _fcurves(action, data_path, group, frames, values):
    for k in range(values.shape[1]):
        fc = action.fcurves.new(data_path, index=k, action_group=group)
        fc.keyframe_points.add(len(frames))
        co = np.empty(2 * len(frames))
        co[0::2] = frames
        co[1::2] = values[:, k]
        fc.keyframe_points.foreach_set("co", co)
        fc.keyframe_points.foreach_set("interpolation", [LINEAR] * len(frames))
        fc.update()


# -- the operator -----------------------------------------------------------------------------
class IMURIG_OT_import_recording(bpy.types.Operator, ImportHelper):
    """Put an IMU recording on the active armature as a new action (imurig retarget)"""

    bl_idname = "imurig.import_recording"
    bl_label = "Import IMU recording"
    bl_options = {"REGISTER", "UNDO"}

    filter_glob: StringProperty(default="*.csv;*.tsv;*.txt;*.sto;*.h5;*.hdf5;*.mat",
                                options={"HIDDEN"})
    heading: StringProperty(
        name="Heading", default="",
        description="the pelvis sensor's axis that points forward (pelvis:+x) or degrees; "
                    "empty: imurig's default")
    tpose: StringProperty(
        name="T-pose", default="",
        description="T-pose time in s or window T0:T1; empty: the first sample")
    map: StringProperty(
        name="Sensor map", default="", subtype="FILE_PATH",
        description="sensor ids -> bones (TOML or OpenSense XML); empty: ids are bone names")
    options: StringProperty(
        name="Other options", default="",
        description="more imurig retarget options, e.g. --interpolate --frame enu")

    def _start(self, context):
        arm = context.active_object
        if arm is None or arm.type != "ARMATURE":
            raise ImurigFailed("select the armature to animate (make it the active object)")
        rec = Path(bpy.path.abspath(self.filepath))
        if not rec.exists():
            raise ImurigFailed(f"recording not found: {rec}")
        exe = find_imurig(context)
        self._arm = arm
        self._rec = rec
        self._tmp = Path(tempfile.mkdtemp(prefix="imurig-blender-"))
        rig = self._tmp / "rig.glb"
        self._out = self._tmp / "motion.bvh"
        self._status(context, f"imurig: exporting {arm.name}")
        export_rig(context, arm, rig)
        fps = context.scene.render.fps / context.scene.render.fps_base
        cmd = retarget_command(exe, rec, rig, self._out, fps, heading=self.heading,
                               tpose=self.tpose, map=self.map, options=self.options)
        self._run = Run(cmd)

    def _status(self, context, text):
        if context.workspace is not None:
            context.workspace.status_text_set(text)

    def _progress(self, context):
        while not self._run.lines.empty():
            line = self._run.lines.get()  # "k/n what"
            step, _, what = line.partition(" ")
            k, _, n = step.partition("/")
            self._status(context, f"imurig: {what} ({k}/{n})")
            try:
                context.window_manager.progress_update(int(k))
            except (ValueError, RuntimeError):
                pass

    def _finish(self, context):
        try:
            self._run.finish()
            action, n = apply_bvh(context, self._arm, self._out, self._rec.stem)
        finally:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._status(context, None)
            context.window_manager.progress_end()
        self.report({"INFO"}, f"imurig: {n} frames of {self._rec.name} on {self._arm.name} "
                              f"(action {action.name!r})")
        return {"FINISHED"}

    def execute(self, context):
        try:
            context.window_manager.progress_begin(0, 4)
            self._start(context)
            if bpy.app.background or context.window is None:
                self._run.proc.wait()
                self._progress(context)
                return self._finish(context)
            self._timer = context.window_manager.event_timer_add(0.1, window=context.window)
            context.window_manager.modal_handler_add(self)
            return {"RUNNING_MODAL"}
        except (ImurigFailed, OSError, subprocess.SubprocessError) as e:
            context.window_manager.progress_end()
            self._status(context, None)
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}

    def modal(self, context, event):
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        self._progress(context)
        if not self._run.done():
            return {"RUNNING_MODAL"}
        context.window_manager.event_timer_remove(self._timer)
        try:
            return self._finish(context)
        except (ImurigFailed, OSError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}


class ImurigPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__ or __name__

    executable: StringProperty(
        name="imurig command", subtype="FILE_PATH", default="",
        description="path of the imurig command (e.g. ~/.venv/bin/imurig); empty: "
                    "$IMURIG_EXECUTABLE, else imurig on PATH")

    def draw(self, context):
        self.layout.prop(self, "executable")


def _menu(self, context):
    self.layout.operator(IMURIG_OT_import_recording.bl_idname, text="IMU recording (imurig)")


CLASSES = (ImurigPreferences, IMURIG_OT_import_recording)


def register():
    for c in CLASSES:
        bpy.utils.register_class(c)
    bpy.types.TOPBAR_MT_file_import.append(_menu)


def unregister():
    bpy.types.TOPBAR_MT_file_import.remove(_menu)
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)
