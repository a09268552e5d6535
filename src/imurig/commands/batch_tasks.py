"""The work of one ``imurig batch`` task, run on a Dask worker or in this process: the same
code as ``imurig retarget`` and ``imurig synth`` (their ``convert`` and ``make``), printing
nothing. Each returns ``frames``, the ``notes`` it collected and, for a clip, its index line
(``info``)."""

from __future__ import annotations

import argparse
import zlib

import numpy as np


def retarget_task(task) -> dict:
    """``imurig retarget INPUT --rig RIG -o OUTPUT [options]`` for one batch task."""
    from . import retarget

    args = argparse.Namespace(**task.options, recording=task.input, rig=task.rig,
                              output=task.output)
    notes: list[str] = []
    _, anim, _ = retarget.convert(args, notes)
    return {"frames": anim.n_frames, "notes": notes}


def clip_seed(seed: int, name: str) -> int:
    """The seed of the clip file ``name`` in a batch of base ``seed``: the first 32-bit word of
    ``numpy.random.SeedSequence([seed, crc32(name)])``. It depends on the file name only, not
    on the clip's folder or place in the batch; ``imurig synth CLIP --seed S`` with it makes
    the same recording."""
    return int(np.random.SeedSequence([int(seed) % 2**32, zlib.crc32(name.encode())])
               .generate_state(1)[0])


def synth_task(task) -> dict:
    """``imurig synth CLIP --seed S [options]`` for one task, written as a dataset file
    (:mod:`imurig.io.synth_h5`) instead of a CSV."""
    from pathlib import Path

    from ..io.synth_h5 import index_row, write_synth_h5
    from . import synth

    args = argparse.Namespace(**task.options, clip=task.input)
    _, res = synth.make(args)
    name = Path(task.input).name
    rec = res.recording
    write_synth_h5(task.output, rec, truth_R=res.truth_R, mountings=res.mountings,
                   truth=res.truth, attrs={"clip": name, "seed": int(args.seed)})
    return {"frames": rec.n_frames, "notes": [f"note: {n}" for n in res.notes],
            "info": index_row(Path(task.output).name, rec, name, int(args.seed))}
