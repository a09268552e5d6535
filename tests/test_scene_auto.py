"""The viewer's (and render's) sensor boxes of a recording given with no --map and no
--heading: the segments and the heading are found from the recording as retarget finds
them, so the boxes are those of the true map and of the heading retarget reports."""

import numpy as np
from scipy.spatial.transform import Rotation

from imurig.mapping import retarget
from imurig.recording import read_recording
from imurig.rigs import builtin_rig
from imurig.viewer.scene import SceneOptions, build_scene
from imurig.viewer.server import Site, find_three

from .conftest import shared


def boxes(character, recording, **kw):
    cfg = build_scene(Site(find_three()), [str(character)],
                      SceneOptions(recording=str(recording), **kw))
    return {b["id"]: b for b in cfg["models"][0]["sensors"]}


def worst_deg(a, b):
    """The largest angle between two boxes' orientations over the frames both have."""
    both = [(p, q) for p, q in zip(a["q"], b["q"], strict=True) if p and q]
    ra = Rotation.from_quat([p for p, _ in both])  # [x, y, z, w]
    rb = Rotation.from_quat([q for _, q in both])
    return float(np.degrees((ra.inv() * rb).magnitude()).max())


def test_the_walking_trial_needs_neither_map_nor_heading(tmp_path):
    walk = shared("data", "opensense_walking_xsens8")
    anim = retarget(read_recording(walk / "IMUData"), builtin_rig("a"))  # no map, no heading
    character = tmp_path / "walk.bvh"
    anim.save(character)
    found = boxes(character, walk / "IMUData")
    xml = boxes(character, walk / "IMUData", sensor_map=str(walk / "myIMUMappings.xml"))
    given = boxes(character, walk / "IMUData", sensor_map=str(walk / "myIMUMappings.xml"),
                  heading=str(anim.report.heading.facing_azimuth_deg))
    assert len(found) == 8
    assert {s: b["bone"] for s, b in found.items()} == {s: b["bone"] for s, b in xml.items()}
    for s in found:
        assert worst_deg(found[s], xml[s]) < 1e-6
        assert worst_deg(found[s], given[s]) < 0.01  # the report's azimuth: 3 decimals
