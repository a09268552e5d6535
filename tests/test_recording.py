"""Native CSV recordings and TOML sensor maps."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig.errors import FormatError, MappingError
from imurig.io.csv import write_recording_csv
from imurig.recording import Recording, read_recording


def write(tmp_path, text, name="rec.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_reads_frame_sensors_missing_cells_and_normalises(tmp_path):
    p = write(tmp_path, "# frame: enu\n# subject: s01\n"
                        "time,hips.w,hips.x,hips.y,hips.z,00B4.x,00B4.y,00B4.z,00B4.w\n"
                        "0.0,1,0,0,0,0,0,0,1.2\n"
                        "0.01,,,,,0,0,0,1\n"
                        "0.02,nan,0,0,0,0.6,0,0,0.8\n")
    rec = read_recording(p)
    assert rec.frame == "enu" and list(rec.sensors) == ["hips", "00B4"]
    assert rec.bones == {"hips": "hips"}
    np.testing.assert_array_equal(rec.valid, [[True, True], [False, True], [False, True]])
    np.testing.assert_allclose(rec.q_GS[0, 1], [1, 0, 0, 0])  # w column last in the file
    np.testing.assert_allclose(rec.q_GS[2, 1], [0.8, 0.6, 0, 0])
    assert rec.rate == pytest.approx(100.0)


def test_round_trip(tmp_path):
    q = Rotation.random(30, random_state=1).as_quat(scalar_first=True).reshape(10, 3, 4)
    q[4, 2] = np.nan
    rec = Recording(np.arange(10) / 60, ["hips", "rightHand", "x1"], q, frame="ned")
    back = read_recording(write_recording_csv(rec, tmp_path / "r.csv"))
    assert back.frame == "ned" and back.sensors == rec.sensors
    np.testing.assert_allclose(back.q_GS, q, atol=1e-8)
    np.testing.assert_allclose(back.times, rec.times, atol=1e-9)


def test_map_file_assigns_bones_and_frame(tmp_path):
    p = write(tmp_path, "time,00B4.w,00B4.x,00B4.y,00B4.z\n0,1,0,0,0\n")
    m = write(tmp_path, 'frame = "ned"\n[sensors]\n"00B4" = "RightUpperArm"\n', "m.toml")
    rec = read_recording(p, sensor_map=m)
    assert rec.frame == "ned" and rec.bones == {"00B4": "rightUpperArm"}


def test_unknown_bone_in_map_names_file_and_line(tmp_path):
    p = write(tmp_path, "time,00B4.w,00B4.x,00B4.y,00B4.z\n0,1,0,0,0\n")
    m = write(tmp_path, '[sensors]\n"00B3" = "hips"\n"00B4" = "rightElbowThing"\n', "m.toml")
    with pytest.raises(MappingError) as e:
        read_recording(p, sensor_map=m)
    assert e.value.line == 3 and "m.toml:3" in str(e.value) and "rightUpperArm" in str(e.value)


@pytest.mark.parametrize("header,match", [
    ("t_ms,hips.w,hips.x,hips.y,hips.z", "not 'time'"),
    ("time,hips.w,hips.x,hips.y", "lacks the column"),
    ("time,hips.w,hips.x,hips.y,hips.q", "column 5"),
    ("time,hips.w,hips.w,hips.x,hips.y,hips.z", "appears twice"),
])
def test_malformed_header(tmp_path, header, match):
    p = write(tmp_path, header + "\n0,1,0,0,0\n")
    with pytest.raises(FormatError, match=match) as e:
        read_recording(p)
    assert e.value.line == 1 and str(p) in str(e.value) and e.value.fix


def test_bad_cells_and_rows_name_the_line(tmp_path):
    p = write(tmp_path, "time,hips.w,hips.x,hips.y,hips.z\n0,1,0,0,0\n0.1,1,zero,0,0\n")
    with pytest.raises(FormatError, match="'zero', not a number") as e:
        read_recording(p)
    assert e.value.line == 3
    p = write(tmp_path, "time,hips.w,hips.x,hips.y,hips.z\n0,1,0,0,0\n0.1,1,0,0\n")
    with pytest.raises(FormatError, match="4 cells") as e:
        read_recording(p)
    assert e.value.line == 3
    p = write(tmp_path, "time,hips.w,hips.x,hips.y,hips.z\n0,1,0,0,0\n0,1,0,0,0\n")
    with pytest.raises(FormatError, match="does not increase"):
        read_recording(p)
    p = write(tmp_path, "time,hips.w,hips.x,hips.y,hips.z\n0,10,0,0,0\n")
    with pytest.raises(FormatError, match="norm 10"):
        read_recording(p)
