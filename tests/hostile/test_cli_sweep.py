"""Every command and every one of its arguments, given hostile values: each run ends with exit
code 2 and an ``imurig CMD: error:`` line (argparse's usage errors included), never a
traceback, an ``internal error``, a hang or a blow-up. Each run is ``imurig.cli.main`` in a
forked child under a memory cap and a deadline (tests/hostile/harness.py).

The options are read from the parser itself, so a new argument is swept without editing this
file; its hostile values follow from its type, choices and name."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import socket
from pathlib import Path

import numpy as np
import pytest

from imurig import cli

from .harness import Tally, isolated

MEMORY = 2 << 30
TIMEOUT = 120.0  # a generous deadline per run on a loaded 2-core machine

NUMBERS = ["nan", "inf", "-inf", "1e300", "-1e300", "99999999999999999999999", "", "abc",
           "0x", "1,5"]
MAYBE_NUMBERS = ["0", "-1"]  # meaningful for some options (a seed, an azimuth): 0 or 2
WINDOWS = ["a:b", "2:1", "nan:1", "0:inf", "", ":", "-2:-1", "1e300:1e301", "1:2:3"]
HEADINGS = ["nan", "inf", "1e300", "pelvis:+q", "nosensor:+x", "", "pelvis:0,0,0",
            "pelvis:nan,0,1"]
FRAMES = ["nosuchframe", "enu;x"]


@pytest.fixture(scope="module")
def place(tmp_path_factory):
    """A folder with valid inputs (the demo's recording and clips, a raw CSV) and hostile
    ones (a FIFO, a socket, binary garbage, an empty file, a folder, a wrong extension)."""
    from imurig.demo import run as run_demo
    from imurig.io.raw_csv import write_raw_csv

    from ..test_fusion import raw_from, smooth_motion

    d = tmp_path_factory.mktemp("sweep")
    with contextlib.redirect_stdout(io.StringIO()):
        run_demo(d / "demo")
    t, R = smooth_motion(0, 2, 100.0, rest_s=1.0, move_s=2.0)
    write_raw_csv(raw_from(t, R, 2), d / "raw.csv")
    os.mkfifo(d / "fifo.csv")
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(d / "sock.csv"))
    (d / "garbage.csv").write_bytes(np.random.default_rng(0).bytes(4096))
    (d / "garbage.glb").write_bytes(b"glTF" + np.random.default_rng(1).bytes(4096))
    (d / "empty.csv").write_bytes(b"")
    (d / "folder").mkdir()
    os.link(d / "demo" / "arm_circles.csv", d / "rec.xyz")
    with contextlib.redirect_stdout(io.StringIO()):
        assert cli.main(["retarget", str(d / "demo" / "arm_circles.csv"), "--rig", "a", "-o",
                         str(d / "anim.csv")]) == 0
    yield d
    sock.close()


def inputs(d: Path) -> list[str]:
    """Hostile values for an input file."""
    return [str(d / "missing.csv"), str(d / "folder"), str(d / "fifo.csv"), "/dev/zero",
            str(d / "sock.csv"), str(d / "garbage.csv"), str(d / "garbage.glb"),
            str(d / "empty.csv"), str(d / "rec.xyz"), ""]


def outputs(d: Path) -> list[str]:
    """Hostile values for an output file."""
    return [str(d / "folder"), "/dev/zero", str(d / "fifo.csv"), "",
            str(d / "no" / "such" / "dir" / "out.csv"), str(d / "out.xyz")]


def bases(d: Path) -> dict[str, list[str]]:
    """A valid command line per command, that finishes quickly."""
    demo = d / "demo"
    rec, clip = str(demo / "arm_circles.csv"), str(demo / "modeling-a.bvh")
    return {
        "retarget": [rec, "--rig", "a", "-o", str(d / "o.bvh")],
        "info": [rec],
        "synth": [clip, "-o", str(d / "s.csv")],
        "evaluate": [str(demo / "modeling-b.bvh"), "--truth", clip],
        "view": [clip, "--no-browser", "--duration", "0.2"],
        "render": [clip, "-o", str(d / "r.png"), "--frames", "1", "--timeout", "60"],
        "live": ["--source", "udp://127.0.0.1:0", "--duration", "0.2"],
        "fuse": [str(d / "raw.csv"), "-o", str(d / "f.csv")],
        "demo": ["-o", str(d / "demo2")],
        "bench": ["--tiny"],
    }


FILE_DESTS = {"recording", "rig", "map", "calibration", "humanoid_map", "file", "clip", "truth",
              "raw", "errors", "files"}
OUTPUT_DESTS = {"output", "truth_out", "json", "plot", "record", "write_humanoid_map"}
WINDOW_DESTS = {"tpose", "second_pose", "align", "reset"}


def hostile(action: argparse.Action, d: Path) -> list[tuple[str, bool]]:
    """(value, must fail) pairs for one argument."""
    dest = action.dest
    if action.choices:
        return [("", True), ("nosuch", True)]
    if action.type in (int, float):
        return [(v, True) for v in NUMBERS] + [(v, False) for v in MAYBE_NUMBERS]
    if not action.option_strings:  # a positional is an input file
        return [(v, True) for v in inputs(d)] + [("a" * 5000, True)]
    if dest in OUTPUT_DESTS:  # a missing folder may be made for the output
        return [(v, "no/such" not in v) for v in outputs(d)]
    if dest in FILE_DESTS:
        return [(v, True) for v in inputs(d)] + ([("nosuchrig", True)] if dest == "rig" else [])
    if dest in WINDOW_DESTS:  # a time or a zero-length window are windows too
        return [(v, True) for v in WINDOWS] + [("1", False), ("0:0", False)]
    if dest == "heading":
        return [(v, True) for v in HEADINGS]
    if "frame" in dest:
        return [(v, True) for v in FRAMES]
    if dest == "source":
        return [(v, True) for v in ("udp://127.0.0.1:abc", "udp://127.0.0.1:99999", "nosuch://x",
                                    "", "serial:///dev/zero?baud=abc", str(d / "fifo.csv"),
                                    "udp://127.0.0.1:0?speed=abc")]
    if "port" in dest or dest in ("vmc", "view"):
        return [(v, True) for v in ("99999", "-1", "abc", "", "nan", "host:99999")]
    # a name (of an animation, a sensor set): may be ignored for an input that has none
    return [(v, False) for v in ("", "nan", "\x00", "a" * 5000)]


def other_bases(d: Path) -> dict[tuple[str, str], list[str]]:
    """Options that act on another kind of input than the command's base: their own base (a
    rig for info's rig options, a recording or a CSV animation for the viewer's)."""
    demo = d / "demo"
    rec, glb = str(demo / "arm_circles.csv"), str(demo / "modeling-a.glb")
    out = {("info", k): ["a"] for k in ("humanoid_map", "write_humanoid_map", "rest")}
    tail = {"view": ["--no-browser", "--duration", "0.2"],
            "render": ["-o", str(d / "r.png"), "--frames", "1", "--timeout", "60"]}
    for cmd, rest in tail.items():
        out[(cmd, "rig")] = [str(d / "anim.csv"), "--rig", "a", *rest]
        for k in ("map", "frame", "heading", "tpose"):
            out[(cmd, k)] = [glb, "--recording", rec, *rest]
    return out


def sweep_cases(command: str, d: Path) -> list[tuple[list[str], bool]]:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    p = sub.choices[command]
    cases: list[tuple[list[str], bool]] = [(bases(d)[command] + ["--no-such-option"], True)]
    for action in p._actions:
        if isinstance(action, argparse._HelpAction) or action.nargs == 0:
            continue
        base = other_bases(d).get((command, action.dest), bases(d)[command])
        for value, must in hostile(action, d):
            # an empty value may mean "not given"; an empty map file is a map of nothing
            must = must and value != "" and not (action.dest == "map" and "empty" in value) \
                and not (command == "demo" and not value.startswith(("/dev", str(d / "fifo"))))
            if action.option_strings:
                flag = action.option_strings[-1]
                argv = _without(base, action.option_strings) + [flag, value]
            else:  # a positional: replace the base's first one
                argv = _replace_positional(base, p, value)
            cases.append((argv, must))
    return cases


def _without(argv, flags):
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
            continue
        if a in flags:
            skip = True
            continue
        out.append(a)
    return out


def _replace_positional(base, p, value):
    takes = {f for a in p._actions if a.option_strings and a.nargs != 0 for f in a.option_strings}
    out, i, done = [], 0, False
    while i < len(base):
        a = base[i]
        if a in takes:
            out += base[i:i + 2]
            i += 2
            continue
        if not a.startswith("-") and not done:
            out.append(value)
            done = True
        else:
            out.append(a)
        i += 1
    return out


class Run:
    """What one CLI run ended with, for the harness (``__hostile_check__``)."""

    def __init__(self, rc, err):
        self.__hostile_check__ = json.dumps({"rc": rc, "err": err[:2000] + err[-1000:]})


def run_cli(argv, cwd=None):
    """``imurig ARGV`` in the folder ``cwd`` (an empty -o means the current folder)."""
    out, err = io.StringIO(), io.StringIO()
    os.environ.pop("IMURIG_DEBUG", None)
    if cwd is not None:
        os.chdir(cwd)  # in the forked child only
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = cli.main(argv)
        except SystemExit as e:  # argparse
            rc = e.code if isinstance(e.code, int) else 2
    return Run(rc, err.getvalue())


def verdict(outcome, must: bool) -> str:
    """ok (exit 2 with an error line, or 0 where allowed) or what went wrong."""
    if outcome.kind != "ok":
        return outcome.kind
    res = json.loads(outcome.detail)
    err = res["err"]
    if "Traceback" in err or "internal error" in err:
        return "traceback"
    if res["rc"] == 2 and ": error:" in err:
        return "refused"
    if res["rc"] == 0 and not must:
        return "accepted"
    return f"exit {res['rc']}"


COMMANDS = ["retarget", "info", "synth", "evaluate", "view", "render", "live", "fuse", "demo",
            "bench"]
KNOWN = {}  # (command, flag, value) -> reason, for finds outside this area not yet fixed


@pytest.mark.slow
@pytest.mark.parametrize("command", COMMANDS)
def test_cli_sweep(place, command, capsys):
    tally = Tally(f"cli {command}")
    bad = []
    for argv, must in sweep_cases(command, place):
        out = isolated(run_cli, [command] + argv, cwd=place, memory=MEMORY, timeout=TIMEOUT)
        v = verdict(out, must)
        tally.counts[v] += 1
        if v not in ("refused", "accepted"):
            bad.append(f"{v}: imurig {command} {' '.join(map(repr, argv))}")
    with capsys.disabled():
        print("\n" + tally.line())
    assert not bad, f"{len(bad)} of {tally.cases} runs:\n" + "\n".join(bad)


def test_internal_error_is_one_line_and_exit_3(monkeypatch, capsys):
    def boom(args):
        raise KeyError("a bug")

    parser = cli.build_parser()
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    args = parser.parse_args(["info", "a"])
    monkeypatch.setattr(parser, "parse_args", lambda argv=None: argparse.Namespace(
        **{**vars(args), "func": boom}))
    monkeypatch.delenv("IMURIG_DEBUG", raising=False)
    assert cli.main(["info", "a"]) == 3
    err = capsys.readouterr().err
    assert err.startswith("imurig info: internal error: KeyError: 'a bug'\n")
    assert "Traceback" not in err and "report" in err
    monkeypatch.setenv("IMURIG_DEBUG", "1")
    assert cli.main(["info", "a"]) == 3
    assert "Traceback" in capsys.readouterr().err


def test_argparse_errors_stay_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["retarget", "--no-such-option"])
    assert e.value.code == 2 and "imurig retarget: error:" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["info", "retarget", "fuse", "synth", "evaluate", "view"])
@pytest.mark.parametrize("special", ["fifo.csv", "/dev/zero", "sock.csv"])
def test_fifo_device_or_socket_input_is_refused_at_once(place, command, special):
    """Reading a FIFO waits for a writer forever, /dev/zero never ends: refused up front."""
    path = special if special.startswith("/") else str(place / special)
    argv = _replace_positional(bases(place)[command],
                               cli.build_parser()._subparsers._group_actions[0]
                               .choices[command], path)
    out = isolated(run_cli, [command] + argv, cwd=place, memory=MEMORY, timeout=TIMEOUT)
    assert verdict(out, True) == "refused", out.detail
    err = json.loads(out.detail)["err"]
    assert path in err and ("FIFO" in err or "device" in err or "socket" in err), err
