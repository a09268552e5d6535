"""The harness itself: each way a case can end is told apart (else a fuzz run could pass blind)."""

import time

import numpy as np

from imurig.errors import ImuRigError

from .harness import isolated


def _raise_user():
    raise ImuRigError("bad", file="x.csv")


def _raise_bug():
    return {}["missing"]


def _allocate():
    return np.ones(1 << 33)  # 64 GiB, far above the cap


def _sleep():
    time.sleep(60)


def test_outcomes_are_told_apart():
    assert isolated(lambda: 1).kind == "ok"
    assert isolated(_raise_user).kind == "error"
    crash = isolated(_raise_bug)
    assert crash.kind == "crash" and "KeyError" in crash.detail
    assert isolated(_allocate, memory=1 << 30).kind == "memory"
    assert isolated(_sleep, timeout=1.0).kind == "timeout"
