"""The ``imurig`` command: a thin dispatcher over :mod:`imurig.commands`.

Every :class:`ImuRigError` is printed as its message (file, line, expected, fix) with exit
code 2, never as a traceback. Anything else that escapes a command is a bug: it is printed as
one ``internal error`` line with how to report it, exit code 3 (the traceback with
``IMURIG_DEBUG=1``); argparse's own usage errors keep exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import sys
import traceback

from .errors import ImuRigError

# in the order `imurig --help` lists them; a name whose module is absent is skipped
COMMANDS = ("retarget", "assign", "demo", "samples", "info", "synth", "evaluate", "view",
            "render", "live", "fuse", "bench", "batch", "angles", "blender_addon")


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
        if "--quiet" not in command._option_string_actions:  # a command may define its own
            short = [] if "-q" in command._option_string_actions else ["-q"]
            command.add_argument(*short, "--quiet", action="store_true",
                                 help="no progress bars (they show only on a terminal anyway)")
    for command in sub.choices.values():
        for action in command._actions:
            if action.type in (int, float):
                flag = action.option_strings[0] if action.option_strings else action.dest
                action.type = checked(action.type, action.dest, flag)
    return p


#: No number an option of imurig takes means anything beyond this (seconds: 30 years; Hz,
#: degrees, ports far less): nan, inf and 1e300 are refused as the parser reads them.
LIMIT = 1e9
POSITIVE = {"rate", "duration", "fps", "timeout", "resample", "dropout_burst"}
NONNEGATIVE = {"noise_deg", "tpose_seconds", "blend_seconds", "start", "fail_above",
               "drift_deg_per_min", "heading_drift_deg_per_min", "animation_index"}
PROBABILITY = {"dropout_rate"}
PORTS = {"port", "ws_port", "control_port", "view"}


def checked(kind, dest: str, flag: str | None = None):
    """``kind`` (int or float) as an argparse type that also refuses what option ``dest``
    (spelt ``flag`` on the command line) cannot mean: a non-finite or huge number, a rate or
    duration that is not positive, a negative amount, a probability outside [0, 1), a port
    outside 0..65535. The refusal ends with the fix, as every imurig error does."""
    flag = flag or dest

    def refuse(text: str, why: str, fix: str):
        return argparse.ArgumentTypeError(f"{text!r} {why}\n  fix: give {flag} {fix}")

    def convert(text: str):
        v = kind(text)  # ValueError: argparse says "invalid float value"
        if kind is float and not (math.isfinite(v) and abs(v) <= LIMIT):
            raise refuse(text, f"is not a finite number within ±{LIMIT:g}", "a finite number")
        if dest in POSITIVE and not v > 0:
            raise refuse(text, "must be greater than 0", "a number above 0")
        if dest in NONNEGATIVE and v < 0:
            raise refuse(text, "must not be negative", "0 or more")
        if dest in PROBABILITY and not 0 <= v < 1:
            raise refuse(text, "is not a probability, 0 <= P < 1", "a value from 0 to below 1")
        if dest in PORTS and not 0 <= v <= 65535:
            raise refuse(text, "is not a port, 0..65535", "a port 1..65535 (0: any free one)")
        return v

    convert.__name__ = kind.__name__  # argparse names the type in its message
    return convert


def refuse_special_files(args) -> None:
    """Refuse any argument that names an existing FIFO, device or socket before a command
    opens it (reading one would wait forever or never end); ``--source`` is a live stream's
    address and may name a serial device."""
    from .errors import FormatError
    from .validate import regular_file

    for dest, value in vars(args).items():
        if dest in ("source", "func", "command"):
            continue
        for v in value if isinstance(value, list) else [value]:
            if isinstance(v, str) and v:
                try:
                    regular_file(v, folder_ok=True)
                except FormatError as e:
                    raise FormatError(f"{e.message} (given as {dest.replace('_', '-')})",
                                      file=v, expected=e.expected, fix=e.fix) from None


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from . import progress

    was = progress.enabled()  # main() called in-process leaves a library caller's choice as it was
    progress.enable(not args.quiet)
    try:
        refuse_special_files(args)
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
    finally:
        progress.enable(was)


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
