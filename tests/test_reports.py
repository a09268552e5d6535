"""The frozen values: what a reader, a rig and a retarget found (imurig.reports), and the
immutable Recording, RawRecording, Skeleton and Animation that carry them."""

from __future__ import annotations

import copy
import json
import pickle
import warnings
from dataclasses import FrozenInstanceError, replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig.io.table import read_table
from imurig.mapping import retarget
from imurig.raw import RawRecording
from imurig.recording import Recording, read_recording
from imurig.reports import (
    ClipReport,
    FrozenDict,
    HeadingReport,
    ReadReport,
    ReportBuilder,
    RetargetReport,
    RigSource,
    TposeReport,
)
from imurig.rigs import builtin_rig, load_rig
from imurig.samples import FILES
from imurig.validate import ImuRigWarning

SENSORS = ("hips", "rightUpperArm")


def _table(path, rows=6, frame_line="# frame: enu\n", spelling="{s}.{c}"):
    q = Rotation.random(rows * len(SENSORS), random_state=3).as_quat(scalar_first=True)
    q = q.reshape(rows, len(SENSORS), 4)
    head = "time," + ",".join(spelling.format(s=s, c=c) for s in SENSORS for c in "wxyz")
    lines = [f"{k / 50:.3f}," + ",".join(f"{v:.9f}" for v in q[k].ravel()) for k in range(rows)]
    path.write_text(frame_line + head + "\n" + "\n".join(lines) + "\n", encoding="utf-8")
    return path, q


def test_a_read_recording_cannot_be_changed_in_place(tmp_path):
    rec = read_recording(_table(tmp_path / "t.csv")[0])
    assert isinstance(rec.report, ReadReport) and rec.report.format == "imurig-csv"
    with pytest.raises(FrozenInstanceError):
        rec.frame = "ned"
    with pytest.raises(FrozenInstanceError):
        rec.report.format = "other"
    with pytest.raises(ValueError, match="read-only"):
        rec.q_GS[0, 0, 0] = 0.5
    with pytest.raises(ValueError, match="read-only"):
        rec.times[0] = 1.0
    with pytest.raises(TypeError, match="read-only"):
        rec.bones["x"] = "hips"
    with pytest.raises(TypeError, match="read-only"):
        rec.report.header["x"] = "y"
    with pytest.raises(AttributeError):
        rec.report.warnings.append("x")  # a tuple


def test_the_callers_arrays_stay_writable():
    """The values hold read-only views: the arrays a caller passed are not frozen with them."""
    q = np.tile([1.0, 0.0, 0.0, 0.0], (3, 1, 1))
    t = np.arange(3.0)
    rec = Recording(times=t, sensors=["s"], q_GS=q, frame="enu")
    q[1, 0] = [0.0, 1.0, 0.0, 0.0]
    t[0] = -1.0
    assert q.flags.writeable and t.flags.writeable and not rec.q_GS.flags.writeable


def test_an_earth_frame_must_be_named():
    with pytest.raises(TypeError, match="frame"):
        Recording(times=[0.0], sensors=["s"], q_GS=[[[1.0, 0, 0, 0]]])


def test_with_methods_return_new_values_and_leave_the_original(tmp_path):
    rec = read_recording(_table(tmp_path / "t.csv")[0])
    moved = rec.with_frame("ned", "given (--frame)")
    assert (rec.frame, moved.frame) == ("enu", "ned")
    assert rec.report.frame_source == "'# frame: enu' line"
    assert moved.report.frame_source == "given (--frame)"
    assert moved.q_GS is not rec.q_GS and np.array_equal(moved.q_GS, rec.q_GS)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        told = rec.with_warning("a note")
    assert [str(x.message) for x in w if x.category is ImuRigWarning] == ["a note"]
    assert told.report.warnings == ("a note",) and rec.report.warnings == ()
    renamed = rec.with_bones({"hips": "spine"})
    assert renamed.bones == {"hips": "spine"} and rec.bones["hips"] == "hips"
    q = rec.q_GS.copy()
    q[2, 1] = np.nan
    holed = rec.with_q_GS(q)
    assert holed.valid.sum() == rec.valid.sum() - 1


def test_a_raw_recording_is_frozen_and_with_units_notes_the_override():
    n = 4
    raw = RawRecording(times=np.arange(n) / 100.0, sensors=["s"], acc=np.ones((n, 1, 3)),
                       gyr=np.zeros((n, 1, 3)), units={"gyr": "deg/s"})
    with pytest.raises(FrozenInstanceError):
        raw.sensors = ("t",)
    with pytest.raises(ValueError, match="read-only"):
        raw.gyr[0, 0, 0] = 1.0
    rad = raw.with_units(gyr="rad/s")
    assert rad.units["gyr"] == "rad/s" and raw.units["gyr"] == "deg/s"
    assert rad.report.unit_overrides == {"gyr": "deg/s -> rad/s"} and not raw.report.unit_overrides


def test_the_builder_refuses_a_misspelt_field():
    notes = ReportBuilder(format="x")
    with pytest.raises(TypeError, match="no field rate_sorce"):
        notes.set(rate_sorce="time column")
    notes.warn("one")
    notes.per_sensor("masked", "s")["zero"] = 2
    report = notes.build(rate_source="time column")
    assert report == ReadReport(format="x", rate_source="time column", warnings=("one",),
                                masked={"s": {"zero": 2}})
    assert isinstance(report.masked, FrozenDict) and isinstance(report.masked["s"], FrozenDict)


def test_reports_survive_pickle_copies_and_json(tmp_path):
    rec = read_recording(_table(tmp_path / "t.csv", frame_line="", spelling="{s}_q{c}")[0])
    assert rec.report.frame_source.startswith("assumed xsens-nwu") and rec.report.warnings
    assert pickle.loads(pickle.dumps(rec.report)) == rec.report
    for back in (pickle.loads(pickle.dumps(rec)), copy.deepcopy(rec)):
        assert back.report == rec.report and np.array_equal(back.q_GS, rec.q_GS, equal_nan=True)
        with pytest.raises(ValueError, match="read-only"):
            back.q_GS[0, 0, 0] = 0.5  # as frozen as the value written
    rig = pickle.loads(pickle.dumps(builtin_rig("b")))
    assert not rig.rest_local.flags.writeable and rig.source == RigSource(kind="builtin",
                                                                          variant="b")
    assert json.loads(json.dumps(rec.report.as_dict()))["warnings"] == list(rec.report.warnings)
    assert json.loads(json.dumps(rec.summary()))["frame_source"] == rec.report.frame_source


def test_every_reader_of_the_samples_says_why_its_frame_is_the_one_it_is(tmp_path):
    """No silent default: a reader names the frame of its file and why."""
    readers = [read_recording(FILES / "walking" / "IMUData",
                              sensor_map=FILES / "walking" / "myIMUMappings.xml"),
               read_recording(FILES / "broad_rotation.csv"),   # raw: fused
               read_table(_table(tmp_path / "a.csv")[0]),
               read_table(_table(tmp_path / "b.csv", frame_line="")[0])]
    for rec in readers:
        assert rec.frame and rec.report.frame_source, rec.source
    assert readers[1].report.fused_from and "fusion" in readers[1].report.frame_source


def test_a_rig_carries_its_source_and_its_tpose_report():
    a = builtin_rig("a")
    assert a.source == RigSource(kind="builtin", variant="a")
    with pytest.raises(FrozenInstanceError):
        a.name = "other"
    with pytest.raises(ValueError, match="read-only"):
        a.rest_local[0, 0] = 0.0
    rig = load_rig("a")
    assert isinstance(rig.source.tpose, TposeReport) and rig.source.tpose.is_tpose
    assert rig.source.tpose.lines() == []
    arms_down = TposeReport(reference="rest pose", reference_kind="A-pose",
                            reference_arm_elevation_deg=-40.0)
    assert "A-pose (arms at -40°)" in arms_down.lines()[0]


def test_a_retarget_reports_heading_held_samples_and_the_rigs_tpose():
    rig = load_rig("a")
    n = 20
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 2, 1))
    q[5:9, 1] = np.nan  # four samples of the arm sensor missing
    rec = Recording(times=np.arange(n) / 50.0, sensors=list(SENSORS), q_GS=q, frame="enu",
                    bones={s: s for s in SENSORS})
    anim = retarget(rec, rig, heading=30.0)
    r = anim.report
    assert isinstance(r, RetargetReport) and isinstance(r.heading, HeadingReport)
    assert r.heading.facing_azimuth_deg == pytest.approx(30.0, abs=1e-9)
    assert r.held == {"rightUpperArm": 4} and r.driven_bones == SENSORS
    assert "missing samples held at the last valid pose: rightUpperArm 4" in r.lines()
    assert r.rig_tpose == rig.source.tpose and r.tpose_frames == (0, 0)
    with pytest.raises(ValueError, match="read-only"):
        anim.local[0, 0, 0] = 0.0
    relabelled = anim.with_report(ClipReport(source="x"))
    assert anim.report is r and relabelled.driven_bones is None
    assert replace(anim, times=anim.times + 1.0).times[0] == pytest.approx(1.0)


def test_a_live_session_says_the_heading_it_found_at_the_tpose():
    """The live session prints the T-pose's heading report: an ENU pelvis sensor at identity
    points its +x east, a compass azimuth of 90°."""
    from imurig.live.session import Session
    from imurig.live.sources import Source

    src = Source(max_age=None)
    session = Session(src, {"hips": "hips"}, "enu", tpose_first=True)
    try:
        src.queue.extend((0.01 * k, "hips", (1.0, 0.0, 0.0, 0.0), 0.01 * k) for k in range(3))
        session.step()
        heading = session.mappers[0].report.heading
        said = [m for m in session.messages if m.startswith("T-pose captured")]
    finally:
        session.close()
    assert said == ["T-pose captured: " + "; ".join(heading.lines())]
    assert heading.facing_azimuth_deg == pytest.approx(90.0, abs=1e-9)
    assert "subject faced 90.0° azimuth" in said[0]


def test_a_read_reports_lines_say_what_the_reader_noticed(tmp_path):
    path, _ = _table(tmp_path / "t.csv", frame_line="", spelling="{s}_q{c}")
    text = path.read_text().splitlines()
    cells = text[2].split(",")
    cells[1:5] = ["", "", "", ""]  # the first sensor's second sample is missing
    text[2] = ",".join(cells)
    path.write_text("\n".join(text) + "\n", encoding="utf-8")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ImuRigWarning)
        lines = read_recording(path).report.lines()
    assert lines[0] == "format: table"
    assert "earth frame: assumed xsens-nwu (no '# frame:' line)" in lines
    assert "masked hips: missing 1" in lines
    assert any(ln.startswith("warning: ") and "assuming xsens-nwu" in ln for ln in lines)
