"""synth on a clip with broken frames: a NaN motion line is a missing sample, and counted."""

import numpy as np

from imurig import synth
from imurig.animation import Animation
from imurig.rigs import builtin_rig


def test_nan_clip_frame_is_a_counted_missing_sample():
    sk = builtin_rig("a")
    n = 40
    local = np.broadcast_to(sk.rest_local, (n, sk.n_joints, 4)).copy()
    local[25, 3] = np.nan  # one joint of one frame: a broken motion line
    anim = Animation(skeleton=sk, times=np.arange(n) / 30.0, local=local)
    res = synth.synthesize(anim, "full", tpose_seconds=0.5, blend_seconds=0.0)
    rec = res.recording
    absent = ~np.all(np.isfinite(rec.q_GS), axis=-1)
    assert absent.any(), "the broken frame should leave missing samples"
    # every missing sample is reported, and nothing else is
    assert rec.report.synthesis["missing_samples"] == int(absent.sum())
    assert any("NaN" in note for note in res.notes)
