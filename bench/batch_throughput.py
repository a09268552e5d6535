"""Throughput of `imurig batch` with 1 and 2 local Dask workers, and in-process without Dask,
on the same tasks, measured in the same run (interleaved, best of N each, so that a loaded
machine slows all alike).

The tasks are copies of the shipped walking trial (Xsens folder, 8 sensors, 13 s at 100 Hz)
retargeted onto the built-in rig ``a`` as BVH. Each timing is the whole command, as a user
waits for it: the cluster's start included.

``python -m bench.batch_throughput [--tasks 16] [--repeat 3]`` prints tasks per second for
each and the ratio of 2 workers to 1 (2.0 would be perfect scaling on two cores).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WALK = ROOT / "src" / "imurig" / "samples" / "files" / "walking"


def _no_dask(tmp: Path) -> dict:
    shim = tmp / "no-dask" / "distributed"
    shim.mkdir(parents=True, exist_ok=True)
    (shim / "__init__.py").write_text("raise ImportError('distributed is not installed')\n")
    return {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(shim.parent), *filter(None, [os.environ.get("PYTHONPATH")])])}


def _wall(cmd: list[str], env=None) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   env=env)
    return time.perf_counter() - t


def measure(tasks: int = 16, repeat: int = 3) -> dict:
    import importlib.util

    if importlib.util.find_spec("distributed") is None:
        return {"status": "not measured: Dask is not installed (pip install 'imurig[dask]')"}
    with tempfile.TemporaryDirectory(prefix="imurig-bench-batch-") as tmp:
        tmp = Path(tmp)
        trials = tmp / "trials"
        for i in range(tasks):
            shutil.copytree(WALK / "IMUData", trials / f"walk{i:03d}")
        base = [sys.executable, "-m", "imurig", "batch", str(trials), "--map",
                str(WALK / "myIMUMappings.xml"), "--heading", "pelvis:+z", "--rig", "a",
                "--format", "bvh", "-q"]
        runs = {"1 worker": (base + ["--workers", "1"], None),
                "2 workers": (base + ["--workers", "2"], None),
                "in-process": (base, _no_dask(tmp))}
        best = {k: float("inf") for k in runs}
        for r in range(repeat):
            for name, (cmd, env) in runs.items():
                out = tmp / f"out-{r}-{name.replace(' ', '')}"
                best[name] = min(best[name], _wall(cmd + ["-o", str(out)], env))
    res = {k: {"seconds": v, "tasks_per_s": tasks / v} for k, v in best.items()}
    res["ratio_2_to_1"] = best["1 worker"] / best["2 workers"]
    res["tasks"], res["repeat"], res["cores"] = tasks, repeat, len(os.sched_getaffinity(0))
    return res


def lines(r: dict) -> list[str]:
    """The docs/performance.md section."""
    if "status" in r:
        return ["## Batch throughput", "", r["status"]]
    row = "| {} | {:.2f} s | {:.2f} |"
    return ["## Batch throughput", "",
            f"`imurig batch` of {r['tasks']} copies of the walking trial onto rig a as BVH, "
            f"each timing the whole command (cluster start included), best of {r['repeat']}, "
            f"interleaved, {r['cores']} cores (`python -m bench.batch_throughput`):", "",
            "| where | wall | tasks/s |", "|---|---|---|",
            row.format("in-process (no Dask)", r["in-process"]["seconds"],
                       r["in-process"]["tasks_per_s"]),
            row.format("local Dask, 1 worker", r["1 worker"]["seconds"],
                       r["1 worker"]["tasks_per_s"]),
            row.format("local Dask, 2 workers", r["2 workers"]["seconds"],
                       r["2 workers"]["tasks_per_s"]), "",
            f"2 workers / 1 worker: **{r['ratio_2_to_1']:.2f}×** the throughput (2.0 would be "
            "perfect scaling on two cores)."]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", type=int, default=16)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--markdown", action="store_true", help="also print the docs section")
    args = p.parse_args(argv)
    r = measure(args.tasks, args.repeat)
    if "status" in r:
        print(r["status"])
        return 1
    print(f"{r['tasks']} retargets (walking trial -> rig a, BVH), best of {r['repeat']}, "
          f"{r['cores']} cores:")
    for k in ("in-process", "1 worker", "2 workers"):
        print(f"  {k:>10}: {r[k]['seconds']:6.2f} s  {r[k]['tasks_per_s']:5.2f} tasks/s")
    print(f"ratio 2 workers / 1 worker: {r['ratio_2_to_1']:.2f}x throughput")
    if args.markdown:
        print("\n".join(lines(r)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
