"""The benchmark harness on tiny inputs (no timing is asserted: it checks the harness)."""

import re
import subprocess
import sys

from .conftest import REPO


def test_bench_harness_runs_and_reports_every_section():
    r = subprocess.run([sys.executable, "-m", "imurig", "bench", "--tiny", "--no-peers"],
                       cwd=REPO, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    for section in ("## Batch retarget: synthetic hour", "## Live", "## Readers",
                    "## Footprint"):
        assert section in out
    assert re.search(r"p50 [0-9.]+ ms, p99 [0-9.]+ ms", out)
    assert re.search(r"- csv: [0-9.]+ MB/s", out) and re.search(r"- xsens: [0-9.]+ MB/s", out)
    fps = [float(x.replace(",", "")) for x in re.findall(r"([0-9,]+) frames/s", out)]
    assert fps and min(fps) > 0
