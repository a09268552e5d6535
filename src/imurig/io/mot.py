"""OpenSim motion files (``.mot``): a model's coordinates over time, angles in degrees.

Layout (what OpenSim's Storage and TimeSeriesTable read)::

    walk
    version=1
    nRows=2432
    nColumns=19
    inDegrees=yes
    undetermined_coordinates=pelvis_tx,pelvis_ty,...   (the sensors do not give these)
    locked_coordinates=none                            (the model holds these at zero)
    model=Rajagopal 2015
    endheader
    time<TAB>pelvis_tilt<TAB>...

Written from an animation by :func:`write_mot`: the segments its sensors drove
(:func:`imurig.angles.segments_from_animation`), the coordinates of the model's joints that they
determine (:func:`imurig.angles.coordinates`; the Rajagopal 2015 model unless ``model`` names
an ``.osim`` file), one column each; the others are listed in the header, never guessed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import angles as A
from ..errors import ImuRigError
from ..formats import REGISTRY
from .atomic import atomic_open


def model_of(model) -> A.Model:
    """``model``: None (Rajagopal 2015), an :class:`angles.Model` or the path of an .osim."""
    if model is None:
        return A.RAJAGOPAL
    if isinstance(model, A.Model):
        return model
    from .osim import read_osim

    return read_osim(model)


def mot_coordinates(anim, model=None) -> tuple[A.Model, A.Coordinates]:
    """The model and the coordinates that ``anim``'s sensors determine."""
    m = model_of(model)
    bodies = A.bodies_of(A.segments_from_animation(anim), m)
    if not bodies:
        raise ImuRigError("no sensor drives a segment of the model",
                          expected="sensors on " + ", ".join(sorted(A.BONE_TO_BODY)),
                          fix="map the sensors to the pelvis, thighs, shanks, feet, trunk, "
                              "arms")
    c = A.coordinates(m, bodies)
    if not c.names:
        raise ImuRigError("the sensors determine none of the model's coordinates",
                          expected="a pelvis sensor, or two sensors on the two sides of a "
                                   "joint", fix="add a pelvis (hips) sensor")
    return m, c


def write_table(path, times, columns: dict[str, np.ndarray], *, name: str,
                header: dict[str, str] | None = None, degrees: bool = True) -> Path:
    """A .mot/.sto table: ``time`` then ``columns``, with the ``header`` key=value lines."""
    path = Path(path)
    names = list(columns)
    data = np.column_stack([np.asarray(times, float)] + [np.asarray(columns[c], float)
                                                         for c in names])
    lines = [name, "version=1", f"nRows={data.shape[0]}", f"nColumns={data.shape[1]}",
             f"inDegrees={'yes' if degrees else 'no'}"]
    for k, v in (header or {}).items():
        lines.append(f"{k}={v}")
    lines.append("endheader")
    with atomic_open(path) as f:
        f.write("\n".join(lines) + "\n")
        f.write("\t".join(["time", *names]) + "\n")
        np.savetxt(f, data, fmt="%.10g", delimiter="\t")
    return path


def write_mot(anim, path, *, model=None) -> Path:
    """Write the model coordinates of ``anim`` as an OpenSim motion (module docstring)."""
    m, c = mot_coordinates(anim, model)
    cols = A.coordinates_deg(c, m)
    header = {"undetermined_coordinates": ",".join(c.undetermined) or "none",
              "locked_coordinates": ",".join(c.locked) or "none",
              "model": m.name.replace("\n", " "),
              "fit_residual_deg": ",".join(f"{b}:{v:.2f}" for b, v in c.residual_deg.items())}
    return write_table(path, anim.times, cols, name=Path(path).stem, header=header)


REGISTRY.add_writer("mot", write_mot, extensions=(".mot",),
                    describe="OpenSim .mot joint coordinates (degrees; no rig needed)")
