"""The floor and the foot contacts the viewer draws for a character (``/config.json``).

The floor is the rig's rest floor, the height root motion puts a planted foot on
(:func:`imurig.rootmotion.foot_geometry`), used where the clip's feet do stand on it (a motion
capture clip with its own floor, or an in-place clip whose feet float, keeps the page's own
floor: the lowest point of the clip). A moving clip whose rig has no rest height (a BVH root at
the origin at rest, ``OFFSET 0 0 0``, as imurig writes it) gets the floor its feet stand on.
The contacts are the stance weights of root motion run
on the clip's rotations (:class:`imurig.rootmotion.RootMotion` over the clip, the result a
retarget with ``--root legs`` computed), per foot: planted while a contact point of that foot
carries at least half its weight. They are drawn only when the clip's root moves: a character
held in place slides its "planted" foot.

Heights are along the rig frame's up axis, which is the page's y (glTF and BVH are y up).
"""

from __future__ import annotations

import numpy as np

from .. import progress
from .. import quat as Q
from ..errors import ImuRigError

ON_FLOOR = 0.02     # × leg length: the clip's feet stand on the rig floor (median lowest point)
CHUNK = 5000        # frames per step of the stance logic (a progress bar beyond 4 of them)
_SIDES = ("left", "right")


def feet(sk, geo) -> list[dict]:
    """``[{"side", "joint"}]``: the foot joint of each side, where its marker is drawn (the
    order of the live stream's ``contact`` flags)."""
    return [{"side": side, "joint": sk.names[int(geo.joints[np.nonzero(geo.side == k)[0][0]])]}
            for k, side in enumerate(_SIDES)]


def ground_info(anim) -> dict:
    """``{"floor", "rootJoint", "feet", "contact"}`` for the page from an :class:`Animation`
    whose skeleton is T-pose normalised as :func:`imurig.rigs.load_rig` does it: ``floor``
    the rig floor's height or None, ``rootJoint`` the root joint's name (the live stream moves
    it), ``feet`` (:func:`feet`, empty for a rig without), ``contact`` None or ``{"times":
    [s], "planted": [[0/1 per frame] per foot]}``."""
    from ..rootmotion import RootMotion, contact_points, foot_geometry, planted_feet

    sk = anim.skeleton
    root = int(np.nonzero(sk.parents < 0)[0][0])
    out = {"floor": None, "rootJoint": sk.names[root], "feet": [], "contact": None}
    geo = foot_geometry(sk)
    if isinstance(geo, str) or anim.n_frames == 0:
        return out
    out["feet"] = feet(sk, geo)
    p = contact_points(sk, geo, anim.local)  # (N, K, 3) in W, the root at its rest offset
    # ... moved by the root's displacement from that offset (the clip's root translation)
    moved = Q.rotate(sk.root_parent, anim.root_translation - sk.offsets[geo.root])
    lowest = (p @ geo.up).min(axis=1) + moved @ geo.up
    moves = np.ptp(anim.root_translation, axis=0).max() > 1e-3 * geo.leg_length
    if abs(float(np.median(lowest)) - geo.floor) <= ON_FLOOR * geo.leg_length:
        out["floor"] = round(float(geo.floor), 6)
    elif moves and not np.any(sk.offsets[geo.root]):
        # a root at the origin at rest (BVH ROOT OFFSET 0 0 0, as imurig and CMU write it):
        # the file has no rest height, so the floor is where the walking feet stand
        out["floor"] = round(float(np.median(lowest)), 6)
    if not moves:
        return out
    # the stance logic over the clip in chunks, with a bar for a long take (~0.4 ms a frame)
    rm = RootMotion(sk)
    starts = range(0, anim.n_frames, CHUNK)
    weights = np.concatenate([rm.step(anim.local[a:a + CHUNK], anim.times[a:a + CHUNK]).weights
                              for a in (progress.bar(starts, desc="foot contacts",
                                                     unit="chunk")
                                        if len(starts) > 4 else starts)])
    out["contact"] = {"planted": planted_feet(geo, weights).T.astype(int).tolist(),
                      "times": np.round(anim.times - anim.times[0], 6).tolist()}
    return out


def clip_ground(path, *, animation=None, rig=None) -> dict:
    """:func:`ground_info` of the clip in ``path`` (.glb/.gltf/.vrm animation ``animation``,
    .bvh); a file imurig cannot read a clip from gets no floor and no contacts."""
    from ..synth import load_clip

    try:
        anim = load_clip(path, animation=-1 if animation is None else animation, rig=rig)
    except ImuRigError:
        return {"floor": None, "rootJoint": None, "feet": [], "contact": None}
    return ground_info(anim)
