"""imurig live refuses bad source specs and durations up front: an ImuRigError naming the
value with a fix, exit 2, no traceback (``--duration nan`` used to run for ever, a port or
query that is not a number ended in a ValueError)."""

from __future__ import annotations

import pytest

from imurig.errors import ImuRigError
from imurig.live.sources import open_source

BAD_SOURCES = {
    "udp://127.0.0.1:abc": "port",
    "osc://127.0.0.1:abc": "port",
    "udp://127.0.0.1:99999": "port",
    "udp://127.0.0.1:": "port",
    "udp://[::1": "unknown live source",
    "replay:walk.csv?speed=abc": "speed",
    "replay:walk.csv?speed=-1": "speed",
    "replay:walk.csv?speed=nan": "speed",
    "replay:walk.csv?speed=inf": "speed",
    "replay:walk.csv?sped=2": "speed",
    "serial:///dev/null?baud=abc": "baud",
    "serial:///dev/null?baud=0": "baud",
    "serial:///dev/null?baud=-9600": "baud",
    "serial:///dev/null?baud=1e5": "baud",
}


@pytest.mark.parametrize("spec", list(BAD_SOURCES))
def test_bad_source_spec_is_an_error_with_a_fix(spec, run_cli):
    with pytest.raises(ImuRigError) as e:
        open_source(spec)
    assert e.value.fix and BAD_SOURCES[spec] in str(e.value)
    r = run_cli("live", "--source", spec, "--sensors", "hips", "--duration", "5", timeout=60)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and "fix:" in r.stderr
    assert BAD_SOURCES[spec] in r.stderr


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "-1", "0"])
def test_duration_must_be_a_positive_number_of_seconds(value, run_cli):
    r = run_cli("live", "--source", "udp://127.0.0.1:0", "--sensors", "hips",
                f"--duration={value}", timeout=60)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and "--duration" in r.stderr and "fix:" in r.stderr
    assert "listening" not in r.stderr  # refused before anything opened


def test_good_specs_still_open():
    src = open_source("udp://127.0.0.1:0")
    assert src.address[0] == "127.0.0.1" and src.address[1] > 0
    src.sock.close()
