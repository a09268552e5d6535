"""What a live session cannot find from the motion, because it has not seen it yet: which
sensor is where (refused, naming `imurig assign`), and the facing (the pelvis sensor's +x is
assumed, and said to be)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig.errors import MappingError
from imurig.io.csv import write_recording_csv
from imurig.live.online import OnlineMapper
from imurig.recording import Recording
from imurig.rigs import builtin_rig
from imurig.synth import arm_circles, virtual_recording

from .conftest import imurig_cli


def test_a_replay_whose_ids_name_no_segment_is_refused_naming_assign(tmp_path):
    t, truth = arm_circles(rate=30.0)
    rec = virtual_recording(t, truth, seed=2)
    ids = [f"00B4{k:04X}" for k in range(len(rec.sensors))]  # Xsens-style serials
    path = write_recording_csv(Recording(times=rec.times, sensors=ids, q_GS=rec.q_GS,
                                         frame=rec.frame), tmp_path / "take.csv")
    r = imurig_cli("live", "--source", f"replay:{path}", "--rig", "a", "--duration", "1")
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert f"the sensor ids of {path} name no segment" in r.stderr
    assert f"imurig assign {path} -o map.toml" in r.stderr
    assert "--map map.toml" in r.stderr


def _pelvis_at(rot: Rotation):
    m = OnlineMapper(builtin_rig("a"), {"p": "hips"}, "xsens-nwu")  # --heading auto
    m.update([(0.0, "p", tuple(rot.as_quat(scalar_first=True)), 0.0)], 0.0)
    return m


def test_live_auto_heading_assumes_the_pelvis_x_and_says_so():
    """NWU: the pelvis sensor's +x turned 30° west of north (a yaw of +30° about up) gives
    a facing of azimuth 330°, reported as assumed; with its +x pointing down the capture
    is refused, saying what was assumed."""
    rep = _pelvis_at(Rotation.from_rotvec([0, 0, np.deg2rad(30)])).capture_tpose(0.0)
    assert abs(rep.facing_azimuth_deg - 330.0) < 1e-9
    assert "assumed" in rep.heading_from
    with pytest.raises(MappingError) as e:
        _pelvis_at(Rotation.from_rotvec([0, np.deg2rad(90), 0])).capture_tpose(0.0)
    assert "90° from horizontal" in e.value.message
    assert "assumed the pelvis sensor's +x points forward" in e.value.message
    assert "--heading DEG" in e.value.fix
