"""The one check of a command's output path (``-o``, ``--truth-out``, ``--json``, ``--plot``).

Run before anything is read or computed, so a mistake costs nothing:

* an output that is one of the inputs is refused, whatever the spelling: the same file is
  the same device and inode (``os.stat``), so a hard link, a symbolic link or ``./x`` is
  caught as well as the same name; an input folder or glob counts every file in it;
* an output onto an existing folder is refused (a folder output, ``--format xsens``, onto an
  existing file likewise);
* an output below an existing file (``take.csv/out.bvh``) is refused;
* a missing parent folder is fine: the writer creates it (:mod:`imurig.io.atomic`);
* the format is the extension; an unknown one is refused;
* a ``.gltf`` output writes a ``.bin`` beside it (``walk.gltf`` -> ``walk.bin``): that file is
  checked as an output too.
"""

from __future__ import annotations

import glob
import os
import stat
from pathlib import Path

from ..errors import ImuRigError


def _identity(path) -> tuple[int, int] | None:
    try:
        st = os.stat(path)
    except (OSError, ValueError):
        return None
    return st.st_dev, st.st_ino


def _input_files(spec) -> list[str]:
    """The files an input spec names: the file, every file directly in a folder, every
    match of a glob."""
    s = str(spec)
    if os.path.isdir(s):
        try:
            return [e.path for e in os.scandir(s)]
        except OSError:
            return []
    if os.path.exists(s):
        return [s]
    return glob.glob(s) if glob.has_magic(s) else []


def check_output(out, inputs, allowed, *, option: str = "-o", folder: bool = False) -> str:
    """Refuse ``out`` when it is one of ``inputs`` (paths, folders or globs; None skipped),
    an existing folder (a file when ``folder``), below a file, or (unless ``folder`` or
    ``allowed`` is None) of an extension not in ``allowed``. Returns the lower-cased
    extension (the format)."""
    out = Path(out)
    ext = out.suffix.lower()
    try:
        st = os.stat(out)
    except (OSError, ValueError):
        st = None
    if st is not None and stat.S_ISDIR(st.st_mode) and not folder:
        raise ImuRigError(f"{option} names an existing folder", file=out,
                          expected="a file name" + (f" ending in {' or '.join(allowed)}"
                                                    if allowed else ""),
                          fix=f"give {option} a file inside it, e.g. "
                              f"{out / ('take' + (allowed[0] if allowed else ''))}")
    if st is not None and folder and not stat.S_ISDIR(st.st_mode):
        raise ImuRigError(f"{option} names an existing file, and this output is a folder",
                          file=out, fix=f"give {option} a new or existing folder name")
    parent = out.absolute().parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ImuRigError(f"{option} lies below {parent}, which is a file, not a folder",
                          file=out, fix=f"give {option} a path inside a folder")
    me = None if st is None else (st.st_dev, st.st_ino)
    for spec in inputs:
        if spec is None:
            continue
        # an output not written yet can still be named twice (-o and --truth-out)
        files = _input_files(spec) if me else [spec]
        for f in files:
            if (_identity(f) == me) if me else Path(f).resolve() == out.resolve():
                same = "" if Path(f) == out else f" ({f})"
                raise ImuRigError(f"refusing to overwrite the input file {out}{same}",
                                  file=out, expected="an output that is not an input",
                                  fix=f"choose another output name with {option}")
    # after the input check: writing onto an input is the graver mistake to name
    if not folder and allowed is not None and ext not in allowed:
        raise ImuRigError(f"cannot write {out.name}: unknown output format {out.suffix!r}",
                          file=out, expected=" or ".join(allowed),
                          fix=f"give {option} a file name ending in " + " or ".join(allowed))
    if ext == ".gltf" and not folder:  # its binary goes beside it, and is an output too
        try:
            check_output(out.with_suffix(".bin"), inputs, None, option=option)
        except ImuRigError as e:
            raise ImuRigError(f"{out.name} writes its binary beside it as "
                              f"{out.with_suffix('.bin').name}: {e.message}", file=out,
                              fix=f"choose another name with {option}, or write .glb "
                                  "(one file)") from None
    return ext
