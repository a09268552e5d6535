"""Sample files shipped with imurig (``imurig samples -o DIR`` writes them out).

Real characters and recordings whose licences allow redistribution, each with its
attribution in ``README.md`` and its licence text in ``LICENSES/``; the files are in
``files/`` as ``tools/make_samples.py`` made them from the originals.
"""

from __future__ import annotations

from pathlib import Path

HERE = Path(__file__).resolve().parent
FILES = HERE / "files"
README = HERE / "README.md"
LICENSES = HERE / "LICENSES"


def shipped() -> dict[str, Path]:
    """Every file ``imurig samples`` writes: its path relative to the output folder -> the
    shipped file. The attribution README and the licences come with the data."""
    out = {p.relative_to(FILES).as_posix(): p for p in sorted(FILES.rglob("*")) if p.is_file()}
    out["README.md"] = README
    out.update({f"LICENSES/{p.name}": p for p in sorted(LICENSES.iterdir()) if p.is_file()})
    return out
