"""What imurig sends over VMC, against the protocol's message list (protocol.vmc.info,
Marionette spec, Performer -> Marionette) and Unity's HumanBodyBones, both written here by
hand; the bundle is parsed with python-osc, not with imurig's own code; and docs/vmc.md's
table names exactly the messages sent."""

from __future__ import annotations

import re

import numpy as np
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_message import OscMessage

from imurig import quat as Q
from imurig.live.sinks import VmcSink

from .conftest import REPO

# address -> the type-tag strings the spec gives it (by protocol version)
SPEC = {
    "/VMC/Ext/OK": {",i", ",iii", ",iiii"},
    "/VMC/Ext/T": {",f"},
    "/VMC/Ext/Root/Pos": {",s" + "f" * 7, ",s" + "f" * 13},
    "/VMC/Ext/Bone/Pos": {",s" + "f" * 7},
    "/VMC/Ext/Blend/Val": {",sf"},
    "/VMC/Ext/Blend/Apply": {","},
}
HUMAN_BODY_BONES = set("""Hips LeftUpperLeg RightUpperLeg LeftLowerLeg RightLowerLeg LeftFoot
RightFoot Spine Chest UpperChest Neck Head LeftShoulder RightShoulder LeftUpperArm RightUpperArm
LeftLowerArm RightLowerArm LeftHand RightHand LeftToes RightToes LeftEye RightEye Jaw""".split()
                       + [f"{s}{f}{p}" for s in ("Left", "Right")
                          for f in ("Thumb", "Index", "Middle", "Ring", "Little")
                          for p in ("Proximal", "Intermediate", "Distal")])


def _messages(dgram: bytes) -> list[OscMessage]:
    assert OscBundle.dgram_is_bundle(dgram)
    out = []
    for item in OscBundle(dgram):
        assert isinstance(item, OscMessage)  # no nested bundles
        out.append(item)
    return out


def _tags(m: OscMessage) -> str:
    return "," + "".join("s" if isinstance(a, str) else "i" if isinstance(a, int) else "f"
                         for a in m.params)


def _bundle():
    sink = VmcSink()
    rng = np.random.default_rng(4)
    local = Q.normalize(rng.normal(size=(sink.skeleton.n_joints, 4)))
    root = sink.skeleton.offsets[0] + np.array([0.3, -0.1, 1.2])
    return sink, local, _messages(sink.bundle(12.5, local, root))


def test_every_message_is_in_the_protocols_list_with_its_type_tags():
    _, _, msgs = _bundle()
    for m in msgs:
        assert m.address in SPEC, m.address
        assert _tags(m) in SPEC[m.address], (m.address, _tags(m))
    ok = [m for m in msgs if m.address == "/VMC/Ext/OK"]
    assert len(ok) == 1 and ok[0].params[0] == 1  # "loaded"
    (t,) = [m.params[0] for m in msgs if m.address == "/VMC/Ext/T"]
    assert t == 12.5
    (root,) = [m for m in msgs if m.address == "/VMC/Ext/Root/Pos"]
    assert root.params[0] == "root"  # the spec fixes the name


def test_bones_are_unity_human_body_bones_each_once_with_unit_rotations():
    sink, local, msgs = _bundle()
    bones = [m for m in msgs if m.address == "/VMC/Ext/Bone/Pos"]
    names = [m.params[0] for m in bones]
    assert set(names) <= HUMAN_BODY_BONES
    assert len(names) == len(set(names)) >= 15
    for must in ("Hips", "Spine", "Head", "LeftUpperArm", "RightLowerLeg", "LeftFoot"):
        assert must in names
    xyzw = np.array([m.params[4:8] for m in bones])
    assert np.allclose(np.linalg.norm(xyzw, axis=1), 1, atol=1e-6)
    # the rotations are those given, x y z w (float32)
    want = Q.to_xyzw(local[sink.joints])
    assert np.allclose(np.abs(np.sum(xyzw * want, axis=1)), 1, atol=1e-6)


def test_the_docs_table_names_exactly_what_is_sent():
    _, _, msgs = _bundle()
    text = (REPO / "docs" / "vmc.md").read_text(encoding="utf-8")
    table = set(re.findall(r"^\| `(/VMC/[^`]+)`", text, flags=re.M))
    assert table == {m.address for m in msgs}
    assert "39539" in text and "EVMC4U" in text and "VSeeFace" in text
