"""``imurig batch``: retarget many recordings onto one or more rigs, or synthesise virtual
sensors on many clips, locally or on a Dask cluster (the engine: :mod:`imurig.batch`)."""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from ..errors import ImuRigError
from .formats_help import FormatsHelp

EXAMPLE = """example:
  imurig batch samples/walking/IMUData --map samples/walking/myIMUMappings.xml \\
      --heading pelvis:+z --rig samples/CesiumMan.glb samples/RobotExpressive.glb -o out
  imurig batch "trials/*.csv" trials/s01 --rig character.glb --format bvh -o anims --resume
  imurig batch trials --rig character.glb --scheduler tcp://10.0.0.5:8786 -o /shared/anims
  imurig batch --synth clips/ --sensors full --noise-deg 1 --seed 7 -o dataset

One task per (input, rig), each exactly `imurig retarget INPUT --rig RIG -o OUTDIR/NAME` with
the options given: NAME is <input stem>[.<rig stem>].<format> (the rig's stem with several
rigs). A folder is one input when a reader reads it as one recording (an Xsens export
folder); any other folder gives each recording in it. OUTDIR/summary.csv has a row per task
(input,rig,status,frames,seconds,output,error); a broken input fails its own row and the exit
code is then 1. --resume skips a task whose output is newer than its input and rig; Ctrl-C
stops, leaving every output complete or absent.

Runs on a local Dask cluster of one worker process per core (--workers N), on an existing one
with --scheduler (every worker must see the inputs and OUTDIR at the same paths: checked
first), or, without Dask installed (pip install 'imurig[dask]'), in this process.

--synth: each clip (.bvh in a folder; any clip imurig synth reads when named) becomes
OUTDIR/<clip stem>.h5 with random mountings, noise and drift as the synth options say, and
OUTDIR/index.csv lists them (imurig.io.synth_h5.iter_dataset streams it). The clip's seed is
derived from --seed and its file name, and written in the index: `imurig synth CLIP --seed S`
makes the same recording. With --synth, --heading is the subject's azimuth in degrees,
--frame the earth frame (xsens-nwu, enu, ned) and --rate the sample rate, as in imurig synth."""

#: Files in an input folder that are no sensor recording: skipped, not failed.
NOT_RECORDINGS = (".md", ".toml", ".xml", ".json", ".html", ".pdf", ".png", ".jpg", ".jpeg",
                  ".zip", ".bvh", ".fbx", ".vrma", ".glb", ".gltf", ".vrm", ".mot")
CLIP_EXTENSIONS = (".bvh",)  # what --synth takes from a folder
DEFAULT_FORMAT = "glb"
#: batch's own options, which neither command's of the same name stands for
OWN = ("output", "format", "help")


def _adopt(target: argparse.ArgumentParser, source: argparse.ArgumentParser, skip,
           title: str) -> list[argparse.Action]:
    """Give ``target`` the options of another command's parser (so that each is defined once)
    except the ``skip`` dests and those ``target`` has already, in one group ``title``;
    mutually exclusive pairs stay so. Returns the actions taken."""
    group = target.add_argument_group(title)
    exclusive = {id(a): g for g in source._mutually_exclusive_groups for a in g._group_actions}
    made: dict[int, argparse._MutuallyExclusiveGroup] = {}
    taken = []
    for a in source._actions:
        if a.dest in skip or isinstance(a, argparse._HelpAction) or any(
                o in target._option_string_actions for o in a.option_strings):
            continue
        g = exclusive.get(id(a))
        if g is not None:
            if id(g) not in made:
                made[id(g)] = group.add_mutually_exclusive_group()
            made[id(g)]._add_action(a)
        else:
            group._add_action(a)
        taken.append(a)
    return taken


def _parser_of(module) -> argparse.ArgumentParser:
    """A fresh parser of another command (its ``register`` on a throwaway sub-parser set)."""
    sub = argparse.ArgumentParser(add_help=False).add_subparsers()
    module.register(sub)
    return next(iter(sub.choices.values()))


_OWN: dict[str, list[str]] = {}
#: options both commands have, by dest: each with its own meaning (synth's action kept here)
_SHARED: dict[str, argparse.Action] = {}


def register(sub) -> None:
    from . import retarget, synth

    b = sub.add_parser("batch", help="retarget a folder of recordings (or synthesise sensors on "
                                     "many clips), locally or on a Dask cluster",
                       epilog=EXAMPLE, formatter_class=argparse.RawTextHelpFormatter)
    b.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="recordings: files, folders or globs (with --synth: motion clips)")
    b.add_argument("-o", "--output", required=True, metavar="OUTDIR",
                   help="output folder (created; summary.csv goes there)")
    b.add_argument("--rig", nargs="+", action="extend", metavar="RIG",
                   help="rig file(s) (.glb .gltf .vrm .bvh) or built-in a/b: a task per "
                        "(input, rig)")
    b.add_argument("--format", metavar="EXT",
                   help=FormatsHelp("output format, an extension of {writers} without the "
                                    f"dot (default {DEFAULT_FORMAT})"))
    b.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask cluster's scheduler, tcp://HOST:8786 (default: a "
                        "local cluster)")
    b.add_argument("--workers", type=int, metavar="N",
                   help="local worker processes (default one per core); with --scheduler: "
                        "wait for N workers")
    b.add_argument("--resume", action="store_true",
                   help="skip tasks whose output is newer than their input and rig")
    b.add_argument("--synth", action="store_true",
                   help="the inputs are motion clips: write a dataset of virtual sensors "
                        "(one .h5 per clip and index.csv)")
    r = _adopt(b, _parser_of(retarget), {"recording", "rig", "output"},
               "retarget options (as imurig retarget)")
    synth_parser = _parser_of(synth)
    _SHARED.clear()
    _SHARED.update({a.dest: a for a in synth_parser._actions if a.dest not in OWN and any(
        o in b._option_string_actions for o in a.option_strings)})  # --frame, --heading...
    s = _adopt(b, synth_parser, {"clip", "output", "format", "truth_out"},
               "--synth options (as imurig synth)")
    _OWN["retarget"] = [a.dest for a in r if a.dest not in _SHARED]
    _OWN["synth"] = [a.dest for a in s]
    defaults: dict = {}
    for a in r + s:  # as argparse does: the first action of a dest sets its default
        defaults.setdefault(a.dest, a.default)
    b.set_defaults(func=run, _defaults=defaults)


def _refuse_foreign(args, mode: str) -> None:
    """An option of the other mode given (not at its default): refused, naming it."""
    other = "synth" if mode == "retarget" else "retarget"
    for dest in _OWN.get(other, []):
        if getattr(args, dest, None) != args._defaults.get(dest):
            flag = "--" + dest.replace("_", "-")
            raise ImuRigError(f"{flag} is an option of imurig {other}, and this batch "
                              + ("retargets (no --synth)" if mode == "retarget"
                                 else "synthesises (--synth)"),
                              fix=f"drop {flag}" + (", or add --synth" if mode == "retarget"
                                                    else ", or drop --synth"))


def _options(args, dests) -> dict:
    return {d: getattr(args, d) for d in dests}


def _absolute(v):
    """A value naming an existing file or folder (a map, a calibration, a model, a rig) as an
    absolute path, which a worker with another working folder reads too; other values (a
    built-in rig "a", --heading pelvis:+z) as they are."""
    looks = isinstance(v, str) and (os.sep in v or "." in os.path.basename(v))
    return os.path.abspath(v) if looks and os.path.exists(v) else v


def run(args) -> int:
    from .. import batch

    if args.workers is not None and args.workers < 1:
        raise ImuRigError(f"--workers {args.workers} is not a number of workers",
                          fix="give --workers 1 or more")
    outdir = Path(args.output)
    mode = "synth" if args.synth else "retarget"
    _refuse_foreign(args, mode)
    tasks, fn, skipped = (_synth_tasks if args.synth else _retarget_tasks)(args, outdir)
    if not tasks:
        raise ImuRigError("the inputs hold no " + ("motion clip" if args.synth
                                                   else "recording"),
                          file=args.inputs[0], fix="give the files, folders or globs of the "
                          + ("clips (.bvh)" if args.synth else "recordings"))
    batch.check_unique_outputs(tasks)
    if skipped:
        print(f"skipped {len(skipped)} file(s) that are no "
              + ("clip" if args.synth else "recording") + ": "
              + ", ".join(Path(p).name for p in skipped[:5])
              + (" ..." if len(skipped) > 5 else ""), file=sys.stderr)
    outdir.mkdir(parents=True, exist_ok=True)
    previous = batch.read_summary(outdir)
    done = [t for t in tasks if args.resume and batch.is_done(t)]
    todo = [t for t in tasks if t not in done]
    if done:
        print(f"resume: {len(done)} of {len(tasks)} task(s) done already (their output is "
              "newer than their input), skipped")
    rows_by_output = {t.output: batch.carried(t, previous) for t in done}
    try:
        ran = batch.run_tasks(fn, todo, scheduler=args.scheduler, workers=args.workers)
        interrupted = False
    except batch.Interrupted as e:
        ran, interrupted = e.rows, True
    shown = {t.shown_output: t.output for t in todo}
    for row in ran:  # all rows, or those of the tasks that finished before Ctrl-C
        rows_by_output[shown[row.output]] = row
    rows = [rows_by_output[t.output] for t in tasks if t.output in rows_by_output]
    if args.synth:
        _write_index(outdir, tasks, rows_by_output)
    summary = batch.write_summary(outdir, rows)
    from .. import progress

    for row in rows:
        for note in row.notes:
            progress.write(f"{row.input}" + (f" onto {row.rig}" if row.rig else "")
                           + f": {note}")
    if rows:
        print(batch.table(rows))
    failed = sum(not r.ok for r in rows)
    if interrupted:
        print(f"interrupted: {len(rows)} of {len(tasks)} task(s) done, listed in {summary}; "
              "no output is half-written. The same command with --resume does the rest",
              file=sys.stderr)
        raise KeyboardInterrupt
    print(f"{len(rows) - failed} ok, {failed} failed; {summary}")
    return 1 if failed else 0


def _rigs(args) -> list[str | None]:
    return list(dict.fromkeys(args.rig)) if args.rig else []


def _retarget_tasks(args, outdir: Path):
    from .. import batch
    from ..formats import REGISTRY
    from . import retarget
    from .batch_tasks import retarget_task
    from .outputs import check_output

    rigs = _rigs(args)
    if not rigs:
        raise ImuRigError("a batch retarget needs --rig", fix="give --rig RIG (one or more), "
                          "or --synth for motion clips")
    fmt = (args.format or DEFAULT_FORMAT).lower().lstrip(".")
    known = REGISTRY.writer_extensions()
    if "." + fmt not in known:
        raise ImuRigError(f"--format {args.format} is no output format imurig writes",
                          expected=", ".join(e.lstrip(".") for e in known),
                          fix=f"give --format {DEFAULT_FORMAT}, bvh or csv")
    options = {d: _absolute(v)
               for d, v in _options(args, _OWN["retarget"] + list(_SHARED)).items()}
    retarget.check_options(argparse.Namespace(**options))
    files = [v for v in (*map(_absolute, rigs), *options.values())
             if isinstance(v, str) and os.path.isabs(v)]  # rigs, map, calibration, model...
    given = {os.path.realpath(p) for p in files}
    check_output(outdir, [*args.inputs, *files], None, folder=True)
    skipped: list[str] = []

    def wanted(p: Path) -> bool:
        if os.path.realpath(p) in given or p.name == batch.SUMMARY:
            return False
        if p.suffix.lower() in NOT_RECORDINGS or REGISTRY.map_reader(p.suffix):
            skipped.append(str(p))
            return False
        return True

    inputs = batch.expand(args.inputs, is_unit=_is_recording_folder, wanted=wanted)
    tasks = []
    for inp, shown in inputs:
        for rig in rigs:
            name = batch.output_name(inp, "." + fmt, rig if len(rigs) > 1 else None)
            tasks.append(batch.Task(input=os.path.abspath(inp), rig=_absolute(rig),
                                    output=os.path.abspath(outdir / name), shown_input=shown,
                                    shown_output=str(outdir / name), shown_rig=rig,
                                    options=options))
    return tasks, retarget_task, skipped


def _is_recording_folder(p: Path) -> bool:
    """A folder a reader reads as one recording. A folder of folders stands for its first
    sub-folder's files in the registry: it is one recording only when a reader also takes
    that sub-folder itself as a member (one folder per device), not when each sub-folder is
    a recording of its own (trials/s01/, trials/s02/ of Xsens exports)."""
    from ..formats import REGISTRY

    try:
        if not p.is_dir():
            return False
        claim = REGISTRY.claimants(p)
        entries = sorted(c for c in p.iterdir() if not c.name.startswith("."))
        if not claim or any(c.is_file() for c in entries):
            return bool(claim)
        sub = next(c for c in entries if c.is_dir())
        return any(r.sniff is not None and r.claims("", sub) for r in claim)
    except (ImuRigError, OSError, StopIteration):
        return False


def _synth_tasks(args, outdir: Path):
    from .. import batch
    from . import synth
    from .batch_tasks import clip_seed, synth_task
    from .outputs import check_output

    if args.format not in (None, "h5", "hdf5"):
        raise ImuRigError(f"--format {args.format}: a --synth dataset is written as HDF5",
                          fix="drop --format (or give --format h5)")
    if args.rig:
        raise ImuRigError("--rig has no meaning with --synth (the clips carry their skeleton)",
                          fix="drop --rig, or drop --synth to retarget recordings")
    options = {**_options(args, _OWN["synth"]), **_synth_meaning(args)}
    synth.check_options(argparse.Namespace(**options))
    check_output(outdir, args.inputs, None, folder=True)
    skipped: list[str] = []

    def wanted(p: Path) -> bool:
        if p.suffix.lower() in CLIP_EXTENSIONS:
            return True
        skipped.append(str(p))
        return False

    from ..io.synth_h5 import INDEX

    tasks = []
    for inp, shown in batch.expand(args.inputs, is_unit=lambda p: False, wanted=wanted):
        name = batch.output_name(inp, ".h5")
        if name == INDEX:
            continue
        tasks.append(batch.Task(input=os.path.abspath(inp), output=os.path.abspath(outdir / name),
                                shown_input=shown, shown_output=str(outdir / name),
                                options={**options, "seed": clip_seed(args.seed, inp.name)}))
    return tasks, synth_task, [p for p in skipped if not Path(p).name.startswith(".")]


def _synth_meaning(args) -> dict:
    """The options both commands have (``--frame``, ``--heading``, ``--rate``, ``--pose``) as
    imurig synth reads them: its default when not given, else the value through synth's own
    type and choices (``--heading`` in degrees, ``--frame`` an earth frame...)."""
    out = {}
    for dest, action in _SHARED.items():
        v = getattr(args, dest, None)
        flag = action.option_strings[-1]
        if v is None or v == args._defaults.get(dest):
            out[dest] = action.default
            continue
        try:
            v = action.type(str(v)) if action.type else v
        except (ValueError, TypeError, argparse.ArgumentTypeError):
            v = None
        if isinstance(v, float) and not (math.isfinite(v) and abs(v) <= 1e9):
            v = None
        if v is None or (action.choices and v not in action.choices):
            raise ImuRigError(f"{flag} {getattr(args, dest)}: with --synth it is imurig "
                              f"synth's: {action.help}", fix=f"give {flag} as imurig synth "
                              "takes it, or drop it")
        out[dest] = v
    return out


def _write_index(outdir: Path, tasks, rows_by_output) -> None:
    """``OUTDIR/index.csv``: every clip written, in input order (a file a resumed run
    skipped is described from the file itself)."""
    import csv
    import io

    from ..io.atomic import write_text
    from ..io.synth_h5 import INDEX, INDEX_COLUMNS, index_row, read_synth_h5

    lines = []
    for t in tasks:
        row = rows_by_output.get(t.output)
        if row is None or not row.ok:
            continue
        info = row.info
        if not info:  # skipped by --resume: read the file's own description
            try:
                rec = read_synth_h5(t.output)
            except ImuRigError:
                continue
            params = rec.report.synthesis or {}
            info = index_row(Path(t.output).name, rec, str(params.get("clip", "")),
                             int(params.get("seed", 0)))
        lines.append(info)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=INDEX_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(lines)
    write_text(outdir / INDEX, buf.getvalue())
