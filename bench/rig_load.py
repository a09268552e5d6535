"""How long a whole `imurig retarget` of the walking trial onto the Mixamo Soldier takes, beside
the bare ``python -c "import numpy, scipy.spatial.transform"`` it cannot go below, measured in
the same run (interleaved, best of N each, so that a loaded machine slows both alike).

``python -m bench.rig_load [--repeat N]`` prints both times and their ratio (target: <= 2).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
WALK = SHARED / "data" / "opensense_walking_xsens8"
SOLDIER = SHARED / "assets" / "characters" / "mixamo_Soldier.glb"
TARGET = 2.0


def _wall(cmd: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def measure(repeat: int = 7) -> dict:
    with tempfile.TemporaryDirectory(prefix="imurig-bench-") as tmp:
        retarget = [sys.executable, "-m", "imurig", "retarget", str(WALK / "IMUData"),
                    "--map", str(WALK / "myIMUMappings.xml"), "--rig", str(SOLDIER),
                    "--heading", "pelvis:+z", "-q", "-o", str(Path(tmp) / "w.glb")]
        imports = [sys.executable, "-c", "import numpy, scipy.spatial.transform"]
        _wall(imports), _wall(retarget)  # warm the file cache
        t_imp, t_ret = [], []
        for _ in range(repeat):
            t_imp.append(_wall(imports))
            t_ret.append(_wall(retarget))
    return {"imports_s": min(t_imp), "retarget_s": min(t_ret),
            "ratio": min(t_ret) / min(t_imp), "repeat": repeat}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=7)
    args = p.parse_args(argv)
    if not (WALK.is_dir() and SOLDIER.is_file()):
        print(f"needs {WALK} and {SOLDIER}")
        return 1
    r = measure(args.repeat)
    print(f"import numpy, scipy.spatial.transform: {r['imports_s']:.3f} s (best of "
          f"{r['repeat']})")
    print(f"imurig retarget walking trial -> Soldier: {r['retarget_s']:.3f} s")
    print(f"ratio: {r['ratio']:.2f} (target <= {TARGET:g})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
