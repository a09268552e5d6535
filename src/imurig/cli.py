"""The ``imurig`` command: a thin dispatcher over :mod:`imurig.commands`.

Every :class:`ImuRigError` is printed as its message (file, line, expected, fix) with exit
code 2, never as a traceback. Anything else that escapes a command is a bug: it is printed as
one ``internal error`` line with how to report it, exit code 3 (the traceback with
``IMURIG_DEBUG=1``); argparse's own usage errors keep exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback

from .errors import ImuRigError

# in the order `imurig --help` lists them; a name whose module is absent is skipped
COMMANDS = ("retarget", "demo", "samples", "info", "synth", "evaluate", "view", "render", "live",
            "fuse", "bench")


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
    for command in sub.choices.values():  # one flag for every command's progress bars
        command.add_argument("-q", "--quiet", action="store_true",
                             help="no progress bars (they show only on a terminal anyway)")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from . import progress

    progress.enable(not args.quiet)
    try:
        return progress.run(args.func, args)
    except ImuRigError as e:
        print(f"imurig {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return 0
    except Exception as e:  # noqa: BLE001 - the last resort: a bug, told in one line
        return internal_error(args.command, e)


REPORT = ("this is a bug in imurig: please report it with the command line and, if you can, "
          "the input file (run again with IMURIG_DEBUG=1 for the full traceback)")


def internal_error(command: str, e: BaseException) -> int:
    """Print an unexpected exception as one line plus how to report it (the traceback only
    with ``IMURIG_DEBUG=1``) and return exit code 3, apart from 2 for the user's input."""
    if os.environ.get("IMURIG_DEBUG") == "1":
        traceback.print_exception(e, file=sys.stderr)
    msg = " ".join(str(e).split()) or "(no message)"
    print(f"imurig {command}: internal error: {type(e).__name__}: {msg}", file=sys.stderr)
    print(f"  {REPORT}", file=sys.stderr)
    return 3


if __name__ == "__main__":
    sys.exit(main())
