"""``imurig blender-addon``: write the Blender add-on (File > Import > IMU recording)."""

from __future__ import annotations

import argparse

EXAMPLE = """example:
  imurig blender-addon -o imurig_blender.zip

then in Blender (3.4 or newer): Edit > Preferences > Add-ons > Install..., choose the zip, tick
"imurig: IMU recording import"; in its preferences set the imurig command (the path `which
imurig` prints; else $IMURIG_EXECUTABLE or imurig on PATH is used). Select the character's
armature, File > Import > IMU recording (imurig): the recording becomes a new action of that
armature at the scene's frame rate. From a script:
  bpy.ops.imurig.import_recording(filepath="walk.csv", heading="pelvis:+x", tpose="0:1",
                                  map="suit.toml")"""


def register(sub) -> None:
    p = sub.add_parser("blender-addon", help="write the Blender add-on (import a recording onto "
                                             "an armature)",
                       description="Write an installable Blender add-on (zip) that puts an IMU "
                                   "recording on the active armature, running imurig.",
                       epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-o", "--output", default="imurig_blender.zip",
                   help="the add-on zip to write (default imurig_blender.zip)")
    p.set_defaults(func=run)


def addon_zip() -> bytes:
    """The add-on as Blender installs it: ``imurig_blender/__init__.py`` in a zip."""
    import io
    import zipfile
    from importlib import resources

    from ..blender import ADDON_MODULE

    source = resources.files("imurig.blender").joinpath("addon.py").read_bytes()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        info = zipfile.ZipInfo(f"{ADDON_MODULE}/__init__.py", date_time=(2026, 1, 1, 0, 0, 0))
        info.compress_type = zipfile.ZIP_DEFLATED
        info.external_attr = 0o644 << 16
        z.writestr(info, source)
    return buf.getvalue()


def run(args) -> int:
    from pathlib import Path

    from ..io.atomic import write_bytes
    from .outputs import check_output

    out = Path(args.output)
    check_output(out, [], (".zip",))
    write_bytes(out, addon_zip())
    print(f"{out}: the Blender add-on; install it in Blender with Edit > Preferences > "
          "Add-ons > Install..., then File > Import > IMU recording (imurig)")
    return 0
