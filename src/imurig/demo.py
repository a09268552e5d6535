"""``imurig demo``: the seed paper's experiment, synthesised, with its error measured.

Four sensors (pelvis, right upper arm, right forearm, right hand), each strapped on in a
random orientation, the arm swung through full circles in every direction; the recording is
mapped onto both built-in characters (whose bone axes differ completely), BVH and GLB files
are written and read back, and the angular error against the known truth is reported.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import quat as Q
from .io.csv import write_recording_csv
from .mapping import retarget
from .rigs import builtin_rig
from .synth import arm_circles, expected_world_delta, virtual_recording


def _max_err_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.rad2deg(Q.angle_between(a, b)).max())


def run(out_dir="imurig-demo", *, seed: int = 7, heading_deg: float = 63.0,
        frame: str = "xsens-nwu", log=print) -> dict:
    """Run the demo, write files into ``out_dir``; returns the measured errors (degrees)."""
    from .io.bvh import read_bvh
    from .io.gltf import read_gltf_animation

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    times, truth = arm_circles()
    rec = virtual_recording(times, truth, frame=frame, heading_deg=heading_deg, seed=seed)
    rec_path = write_recording_csv(rec, out / "arm_circles.csv")
    log(f"recording: {len(rec.sensors)} sensors at random mountings, {rec.n_frames} frames, "
        f"{rec.duration:.1f} s, earth frame {frame}, subject facing {heading_deg:g}° -> {rec_path}")
    results: dict = {}
    for variant in ("a", "b"):
        rig = builtin_rig(variant)
        anim = retarget(rec, rig, heading=heading_deg)
        rel = anim.world_relative_to_rest()
        err = max(_max_err_deg(rel[:, rig.humanoid[b]],
                               expected_world_delta(truth[b], rig.frame, rig.facing()))
                  for b in truth)
        bvh = anim.save(out / f"modeling-{variant}.bvh")
        glb = anim.save(out / f"modeling-{variant}.glb")
        back_bvh = read_bvh(bvh)
        rel_bvh = back_bvh.in_frame(rig.frame).world_relative_to_rest()
        idx = [back_bvh.skeleton.names.index(n) for n in rig.names]
        bvh_err = _max_err_deg(rel_bvh[:, idx], rel)
        back_glb = read_gltf_animation(glb)
        glb_err = _max_err_deg(back_glb.world_relative_to_rest(), rel)
        results[variant] = {"max_error_deg": err, "bvh_roundtrip_deg": bvh_err,
                            "glb_roundtrip_deg": glb_err, "bvh": str(bvh), "glb": str(glb)}
        log(f"modeling {variant.upper()}: max error vs truth {err:.2e}°; written {bvh.name} "
            f"(read back within {bvh_err:.1e}°) and {glb.name} (within {glb_err:.1e}°)")
    a = retarget(rec, builtin_rig("a"), heading=heading_deg).world_relative_to_rest()
    b = retarget(rec, builtin_rig("b"), heading=heading_deg).world_relative_to_rest()
    results["a_vs_b_deg"] = _max_err_deg(a, b)
    worst = max(results[v]["max_error_deg"] for v in "ab")
    results["max_error_deg"] = worst
    log(f"same world motion on both rigs within {results['a_vs_b_deg']:.2e}°")
    log(f"MAX ANGULAR ERROR: {worst:.2e} degrees "
        f"({'PASS' if worst < 1e-6 else 'FAIL'}: below 1e-6°)")
    return results
