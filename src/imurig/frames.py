"""Named coordinate systems and conversion between them.

Every frame is described by what its three axes mean in the body-centred reference frame
``R`` (right-handed: ``x`` forward, ``y`` left, ``z`` up). For earth frames "forward" means
north, the direction a subject faces at heading 0. ``C_FR`` (rows = F's axes written in R)
maps coordinates: ``v_F = C_FR @ v_R``; between any two frames ``C_BA = C_BR @ C_RA``.

A rotation changes basis as ``R_B = C_BA R_A C_BAᵀ``; as a quaternion
``(w, v) -> (w, det(C_BA) · C_BA v)`` (:func:`convert_quat`). With ``det = -1`` (right- to
left-handed) this equals the seed paper's eq. 5 (``v -> C v, w -> -w`` is the same rotation up
to sign): ``convert_quat(q, "xsens-nwu", "unity")`` is that equation.

In a left-handed frame all formulas of :mod:`imurig.quat` still apply component-wise; only the
interpretation of a positive angle flips (clockwise about the axis), as Unity documents.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ImuRigError

_DIR = {
    "forward": (1.0, 0.0, 0.0),
    "back": (-1.0, 0.0, 0.0),
    "left": (0.0, 1.0, 0.0),
    "right": (0.0, -1.0, 0.0),
    "up": (0.0, 0.0, 1.0),
    "down": (0.0, 0.0, -1.0),
}


@dataclass(frozen=True)
class Frame:
    """A named coordinate system: what its x, y and z axes point at (in words)."""

    name: str
    axes: tuple[str, str, str]  # meaning of +x, +y, +z: forward/back/left/right/up/down
    description: str

    @property
    def C_FR(self) -> np.ndarray:
        """3x3 matrix mapping reference coordinates (x fwd, y left, z up) into this frame."""
        return np.array([_DIR[a] for a in self.axes])

    @property
    def handed(self) -> str:
        """``"right"`` or ``"left"``."""
        return "right" if np.linalg.det(self.C_FR) > 0 else "left"

    @property
    def up(self) -> np.ndarray:
        """Unit up vector in this frame's coordinates."""
        return self.C_FR @ np.array(_DIR["up"])

    @property
    def forward(self) -> np.ndarray:
        """Unit forward vector (north for earth frames; where a character faces by convention)."""
        return self.C_FR @ np.array(_DIR["forward"])

    @property
    def left(self) -> np.ndarray:
        """Unit vector towards a forward-facing subject's left."""
        return self.C_FR @ np.array(_DIR["left"])


FRAMES: dict[str, Frame] = {
    f.name: f
    for f in (
        Frame("xsens-nwu", ("forward", "left", "up"),
              "Xsens legacy earth frame: x north, y west, z up (right-handed)"),
        Frame("enu", ("right", "forward", "up"),
              "earth frame x east, y north, z up (right-handed; Xsens new exports, vqf)"),
        Frame("ned", ("forward", "right", "down"),
              "earth frame x north, y east, z down (right-handed; aviation)"),
        Frame("unity", ("right", "up", "forward"),
              "Unity: left-handed, y up, z forward, x right"),
        Frame("unreal", ("forward", "right", "up"),
              "Unreal Engine: left-handed, z up, x forward, y right"),
        Frame("blender", ("left", "back", "up"),
              "Blender: right-handed, z up, character faces -y (its left is +x)"),
        Frame("gltf", ("left", "up", "forward"),
              "glTF / three.js: right-handed, y up, character faces +z"),
        Frame("maya", ("left", "up", "forward"),
              "Maya (default Y-up): right-handed, y up, character faces +z"),
        Frame("opensim", ("forward", "up", "right"),
              "OpenSim: right-handed, y up, x forward, z to the subject's right"),
        Frame("bvh", ("left", "up", "forward"),
              "BVH as most tools write it: right-handed, y up, character faces +z"),
    )
}
ALIASES = {"nwu": "xsens-nwu", "xsens": "xsens-nwu", "three": "gltf", "threejs": "gltf",
           "glb": "gltf", "vrm": "gltf"}
EARTH_FRAMES = ("xsens-nwu", "enu", "ned")


def get(name: str | Frame) -> Frame:
    """Look a frame up by name (case-insensitive, aliases allowed)."""
    if isinstance(name, Frame):
        return name
    key = str(name).strip().lower()
    key = ALIASES.get(key, key)
    try:
        return FRAMES[key]
    except KeyError:
        raise ImuRigError(
            f"unknown coordinate frame {name!r}",
            expected="one of " + ", ".join(FRAMES),
            fix="pass one of the frame names listed (see docs/frames.md)",
        ) from None


def matrix(to: str | Frame, frm: str | Frame) -> np.ndarray:
    """``C_BA`` (3x3) with ``v_B = C_BA @ v_A``, for ``to = B`` and ``frm = A``."""
    return get(to).C_FR @ get(frm).C_FR.T


def convert_vectors(v, frm, to) -> np.ndarray:
    """Vectors ``(..., 3)`` from frame ``frm`` into frame ``to``."""
    return np.asarray(v, float) @ matrix(to, frm).T


def convert_matrices(R, frm, to) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)``: ``R_B = C R_A Cᵀ``."""
    C = matrix(to, frm)
    return C @ np.asarray(R, float) @ C.T


def convert_quat_by(q, C) -> np.ndarray:
    """Apply the basis change ``C`` (3x3 orthogonal) to quaternions: ``(w, det C · C v)``."""
    q = np.asarray(q, float)
    C = np.asarray(C, float)
    out = np.empty_like(q)
    out[..., 0] = q[..., 0]
    out[..., 1:] = np.linalg.det(C) * (q[..., 1:] @ C.T)
    return out


def convert_quat(q, frm, to) -> np.ndarray:
    """Quaternions ``(..., 4)`` w-first, the same physical rotation written in frame ``to``."""
    return convert_quat_by(q, matrix(to, frm))


def describe() -> str:
    """One line per frame, for ``imurig info --frames`` and the docs."""
    return "\n".join(f"{f.name:10s} {f.handed:5s}-handed  {f.description}"
                     for f in FRAMES.values())
