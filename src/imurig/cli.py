"""The ``imurig`` command: a thin dispatcher over :mod:`imurig.commands`.

Every :class:`ImuRigError` is printed as its message (file, line, expected, fix) with exit
code 2, never as a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .errors import ImuRigError

# in the order `imurig --help` lists them; a name whose module is absent is skipped
COMMANDS = ("retarget", "demo", "info", "synth", "evaluate", "view", "render", "live", "fuse",
            "bench")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="imurig",
        description="Turn body-worn IMU recordings into character animation, no calibration: "
                    "stand in a T-pose, strap the sensors on any way, move.",
        epilog="example: imurig demo -o imurig-demo", formatter_class=argparse.RawTextHelpFormatter)
    from . import __version__

    p.add_argument("--version", action="version", version=f"imurig {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f".commands.{name}", __package__)
        except ModuleNotFoundError as e:
            if e.name == f"{__package__}.commands.{name}":
                continue
            raise
        mod.register(sub)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ImuRigError as e:
        print(f"imurig {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
