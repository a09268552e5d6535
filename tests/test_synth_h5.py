"""The virtual-sensor dataset files (imurig.io.synth_h5): what is written reads back exactly,
through the registry too, and a hostile file is refused (links to other files, shapes that
disagree, non-unit quaternions, an index naming a file outside the dataset)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig import read_recording
from imurig.errors import FormatError
from imurig.recording import Recording

from .conftest import optional, seed

h5py = optional("h5py")

from imurig.io import synth_h5  # noqa: E402 - after the skip without h5py


def recording(n=50, s=3, missing=True) -> tuple[Recording, np.ndarray]:
    rng = np.random.default_rng(seed("synth_h5"))
    q = Rotation.random(n * s, random_state=rng).as_quat(scalar_first=True).reshape(n, s, 4)
    if missing:
        q[7, 1] = np.nan
    rec = Recording(times=np.arange(n) / 60.0, sensors=["hips", "head", "leftHand"], q_GS=q,
                    frame="enu", bones={"hips": "hips", "head": "head",
                                        "leftHand": "leftHand"})
    return rec, rng.normal(size=(n, s, 4))


def write(path, rec, truth_R):
    return synth_h5.write_synth_h5(path, rec, truth_R=truth_R, mountings=np.eye(4)[:3],
                                   attrs={"clip": "walk.bvh", "seed": 42})


def test_a_file_reads_back_exactly_and_through_the_registry(tmp_path):
    rec, truth_R = recording()
    write(tmp_path / "walk.h5", rec, truth_R)
    for got in (synth_h5.read_synth_h5(tmp_path / "walk.h5"),
                read_recording(tmp_path / "walk.h5")):
        np.testing.assert_array_equal(got.times, rec.times)
        np.testing.assert_array_equal(got.q_GS, rec.q_GS)  # NaN where missing, too
        assert tuple(got.sensors) == tuple(rec.sensors) and got.frame == "enu"
        assert got.report.synthesis["seed"] == 42 and got.report.synthesis["clip"] == "walk.bvh"
    np.testing.assert_array_equal(synth_h5.read_truth(tmp_path / "walk.h5")["truth_R"], truth_R)
    write(tmp_path / "again.h5", rec, truth_R)
    assert (tmp_path / "again.h5").read_bytes() == (tmp_path / "walk.h5").read_bytes()


def test_an_external_link_is_refused(tmp_path):
    rec, truth_R = recording()
    write(tmp_path / "walk.h5", rec, truth_R)
    with h5py.File(tmp_path / "walk.h5", "a") as f:
        del f["q_GS"]
        f["q_GS"] = h5py.ExternalLink("/etc/secret.h5", "/q")
    with pytest.raises(FormatError, match="missing or a link to another place"):
        synth_h5.read_synth_h5(tmp_path / "walk.h5")


@pytest.mark.parametrize("change, says", [
    (lambda f: f.__setitem__("times2", 0) or f.__delitem__("times"), "missing"),
    (lambda f: f.attrs.__setitem__("imurig_dataset", "something else"), "not an imurig synth"),
    (lambda f: (f.__delitem__("q_GS"), f.create_dataset("q_GS", data=np.ones((50, 2, 4)))),
     "is float64 \\(50, 2, 4\\)"),
    (lambda f: (f.__delitem__("q_GS"), f.create_dataset("q_GS", data=np.ones((50, 3, 4)))),
     "not a unit quaternion"),
])
def test_a_broken_file_is_refused_with_what_is_wrong(tmp_path, change, says):
    rec, truth_R = recording()
    write(tmp_path / "walk.h5", rec, truth_R)
    with h5py.File(tmp_path / "walk.h5", "a") as f:
        change(f)
    with pytest.raises(FormatError, match=says):
        synth_h5.read_synth_h5(tmp_path / "walk.h5")


def test_the_index_cannot_send_the_loader_outside_the_dataset(tmp_path):
    rec, truth_R = recording()
    write(tmp_path / "outside.h5", rec, truth_R)
    ds = tmp_path / "ds"
    ds.mkdir()
    (ds / "index.csv").write_text(",".join(synth_h5.INDEX_COLUMNS) + "\n"
                                  "../outside.h5,walk.bvh,1,50,60,0.8,hips head leftHand\n")
    with pytest.raises(FormatError, match="outside the dataset"):
        list(synth_h5.iter_dataset(ds))
