"""A stray time stamp (1e300, or seconds read as nanoseconds) is refused where it is read, naming
the row, instead of reaching the writers as a frame time of 1e297 s or a grid of 1e300 frames."""

import numpy as np
import pytest

from imurig.errors import FormatError
from imurig.io.csv import write_recording_csv
from imurig.recording import Recording, read_recording
from imurig.validate import MAX_SPAN, check_times


def _recording(times) -> Recording:
    n = len(times)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 2, 1))
    return Recording(np.asarray(times, float), ["pelvis", "chest"], q, frame="xsens-nwu")


@pytest.mark.parametrize("last", [1e300, MAX_SPAN * 1.01, 1.7e12])
def test_a_stray_last_time_stamp_is_refused_with_its_line(tmp_path, last):
    times = list(np.arange(10) / 60.0) + [last]
    path = write_recording_csv(_recording(times), tmp_path / "take.csv")
    with pytest.raises(FormatError, match="span") as e:
        read_recording(path)
    assert e.value.file and e.value.line is not None
    assert path.read_text().splitlines()[e.value.line - 1].startswith(f"{last:.9f}"[:6])


def test_a_long_but_plausible_take_reads():
    # Unix time stamps and a two-hour take with a pause are real recordings: kept
    t0 = 1.7e9
    times = np.concatenate((t0 + np.arange(100) / 100.0, t0 + 7200 + np.arange(100) / 100.0))
    check_times(times, file="x.csv", lines=np.arange(times.size) + 1)  # does not raise
