"""The raw-signal flags shared by ``imurig fuse``, ``imurig live`` and ``imurig retarget``."""

from __future__ import annotations

UNITS = {"acc": "m/s2, g, mg", "gyr": "rad/s, deg/s", "mag": "uT, nT, gauss, mG, a.u."}
WHAT = {"acc": "accelerometer", "gyr": "gyroscope", "mag": "magnetometer"}


def add_mag_flags(group, mag_help: str, no_mag_help: str) -> None:
    """``--mag`` / ``--no-mag`` (dest ``mag``: True, False, or None = when present)."""
    g = group.add_mutually_exclusive_group()
    g.add_argument("--mag", dest="mag", action="store_true", default=None, help=mag_help)
    g.add_argument("--no-mag", dest="mag", action="store_false", help=no_mag_help)


def add_unit_flags(group, when: str) -> None:
    """``--acc-unit``, ``--gyr-unit``, ``--mag-unit``; ``when`` ends each help text (e.g.
    "when the file does not say")."""
    for kind, units in UNITS.items():
        group.add_argument(f"--{kind}-unit", help=f"{WHAT[kind]} unit {when} ({units})")


def units_of(args) -> dict[str, str]:
    """The units given on the command line, {"acc": "g", ...} (absent ones left out)."""
    return {k: v for k in UNITS if (v := getattr(args, f"{k}_unit", None))}
