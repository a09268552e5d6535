"""The benchmark harness on tiny inputs (no timing is asserted: it checks the harness)."""

import re
import subprocess
import sys

from .conftest import REPO, SHARED, have


def test_bench_harness_runs_and_reports_every_section():
    r = subprocess.run([sys.executable, "-m", "imurig", "bench", "--tiny", "--no-peers"],
                       cwd=REPO, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    for section in ("## Batch retarget: synthetic hour", "## Live", "## Readers",
                    "## Footprint", "## Batch throughput"):
        assert section in out
    if have("distributed"):  # 1 and 2 local workers, their ratio from the same run
        m = re.search(r"local Dask, 1 worker \| ([0-9.]+) s .*?local Dask, 2 workers \| "
                      r"([0-9.]+) s .*?\*\*([0-9.]+)×\*\*", out, re.S)
        assert m and abs(float(m[3]) - float(m[1]) / float(m[2])) < 0.01
    assert re.search(r"p50 [0-9.]+ ms, p99 [0-9.]+ ms", out)
    assert re.search(r"- csv: [0-9.]+ MB/s", out) and re.search(r"- xsens: [0-9.]+ MB/s", out)
    fps = [float(x.replace(",", "")) for x in re.findall(r"([0-9,]+) frames/s", out)]
    assert fps and min(fps) > 0
    if (SHARED / "assets" / "characters" / "mixamo_Soldier.glb").is_file():
        # the whole-process retarget beside the import floor, measured in the same run
        m = re.search(r"onto the Mixamo Soldier .*?: ([0-9.]+) s, beside ([0-9.]+) s .*?"
                      r"([0-9.]+)×", out)
        assert m and float(m[1]) > 0 and float(m[2]) > 0
        assert abs(float(m[3]) - float(m[1]) / float(m[2])) < 0.01


def test_accuracy_report_keeps_the_sections_other_benchmarks_wrote(tmp_path):
    """bench/accuracy.py rewrites docs/accuracy.md; the Fusion section (bench/fusion_broad.py
    and the RepoIMU test) must survive, and a file without one adds nothing."""
    sys.path.insert(0, str(REPO))
    from bench.accuracy import kept_sections

    p = tmp_path / "accuracy.md"
    assert kept_sections(p) == ""
    p.write_text("# Accuracy\n\n## Summary\nold\n\n## Fusion\n\n| trial | 9D |\n|---|---|\n")
    assert kept_sections(p) == "\n## Fusion\n\n| trial | 9D |\n|---|---|\n"
    p.write_text("# Accuracy\n\n## Summary\nno fusion here\n")
    assert kept_sections(p) == ""


def test_speed_checks_report_a_ratio_to_a_floor_of_the_same_run():
    """The speed bounds that once were test assertions run in bench/speed_checks.py: each line
    gives the time and its ratio to a floor measured in the same run (nothing is asserted on
    the figures: a loaded machine must not fail the suite)."""
    r = subprocess.run([sys.executable, "-m", "bench.speed_checks", "--tiny"], cwd=REPO,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    rows = re.findall(r"^(\S+) .* ([0-9.]+) ms +([0-9.]+)x (.+) \(([0-9.]+) ms\)$", r.stdout,
                      re.M)
    assert [row[0] for row in rows] == ["continuous_euler", "humanoid.detect"]
    for _, t, ratio, _, floor in rows:
        if float(floor) > 0.01:  # the ratio is the time over the floor, as printed
            assert abs(float(ratio) - float(t) / float(floor)) <= 0.05 * float(ratio) + 0.1
