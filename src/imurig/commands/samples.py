"""``imurig samples``: write the sample characters and recordings imurig ships."""

from __future__ import annotations

import argparse

EXAMPLE = """example:
  imurig samples -o samples

writes real files to try every command on (the README's tour uses them):
  CesiumMan.glb, RobotExpressive.glb, sphere.vrm      characters (glTF / VRM)
  walking/IMUData/*.txt + walking/myIMUMappings.xml   13 s of an OpenSense Xsens walking trial
  jumping_jacks.bvh                                   10 s of CMU motion capture (13_29)
  broad_rotation.csv                                  12 s of raw acc/gyr/mag (BROAD) for fuse
with README.md (where each file comes from, its author and licence) and LICENSES/.
An existing file with other content is not overwritten (unless --force)."""


def register(sub) -> None:
    p = sub.add_parser("samples", help="write the sample characters and recordings imurig ships",
                       description="Write the sample files that ship with imurig, each with "
                                   "its licence and attribution.",
                       epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-o", "--output", default="samples", help="output folder (default: samples)")
    p.add_argument("--force", action="store_true",
                   help="overwrite files of the same name that differ from the samples")
    p.set_defaults(func=run)


def run(args) -> int:
    import os
    from pathlib import Path

    from ..errors import ImuRigError
    from ..io.atomic import write_bytes
    from ..samples import shipped

    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise ImuRigError("the output is a file, not a folder", file=out,
                          fix="give a folder name, e.g. -o samples")
    files = {out / rel: src.read_bytes() for rel, src in shipped().items()}
    root = os.path.realpath(out)
    for p in files:  # never write through a link, even with --force
        inside = os.path.commonpath([os.path.realpath(p.parent), root]) == root
        if p.is_symlink() or not inside:
            raise ImuRigError("a symbolic link in the output folder would send a sample file "
                              "elsewhere", file=p, expected="plain files and folders",
                              fix="remove the link, or choose another folder")
    clash = [p for p, data in files.items()
             if p.exists() and (not p.is_file() or p.read_bytes() != data)]
    if clash and not args.force:
        raise ImuRigError(f"{len(clash)} file(s) there differ from the samples and would be "
                          f"overwritten, e.g. {clash[0]}", file=out,
                          fix="choose another folder, or add --force to overwrite them")
    for path, data in files.items():
        write_bytes(path, data)
    print(f"{out}: {len(files)} sample files (attribution and licences in "
          f"{out / 'README.md'})")
    return 0
