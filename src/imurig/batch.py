"""Batches of independent tasks (a recording onto a rig, a clip into virtual sensors), run on
Dask, or in this process one after another when Dask is not installed.

A task is one file or folder in and one file out (:class:`Task`); what it does is a function
``fn(task) -> dict`` of the command (``frames`` and ``notes``), passed by reference so that a
Dask worker imports it. Each task's outcome is a :class:`Row` of ``OUTDIR/summary.csv``
(:data:`COLUMNS`): an :class:`~imurig.errors.ImuRigError` or any other exception fails that
row only, with its message on one line.

Where it runs (:func:`run_tasks`):

* ``scheduler=None``: a ``distributed.LocalCluster`` of ``workers`` processes (default: one
  per core), one thread each (the mapping holds the GIL between its numpy calls);
* ``scheduler="tcp://host:8786"``: an existing cluster (``dask scheduler``, ``dask worker``).
  Every path is made absolute and each worker checks it sees the inputs and the output folder
  (:func:`check_shared_paths`: it reads back a token the client wrote there), before any task
  is sent;
* Dask not installed: in this process, one task after another.

Ctrl-C cancels what has not run, stops the cluster and removes the temporary files of the
outputs that were being written (:mod:`imurig.io.atomic`: an output is complete or absent);
the summary then lists the tasks that finished. ``--resume`` skips a task whose output is
newer than its input and its rig (:func:`is_done`).
"""

from __future__ import annotations

import csv
import glob
import io
import logging
import os
import secrets
import signal
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from . import progress
from .errors import ImuRigError

COLUMNS = ("input", "rig", "status", "frames", "seconds", "output", "error")
SUMMARY = "summary.csv"
INSTALL = "pip install 'imurig[dask]'"


@dataclass(frozen=True)
class Task:
    """One unit of work: ``input`` (file or folder) → ``output``, both absolute; ``rig`` a
    rig file (absolute) or a built-in name, None for none; ``shown_*`` the paths as the user
    wrote them (the summary's); ``options`` the command's options (plain data)."""

    input: str
    output: str
    rig: str | None = None
    shown_input: str = ""
    shown_output: str = ""
    shown_rig: str = ""
    options: dict = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class Row:
    """A task's outcome: one line of ``summary.csv`` (``status`` ``ok`` or ``failed``); ``notes``
    the warnings the task collected, ``info`` what the command keeps besides (not written)."""

    input: str
    rig: str
    status: str
    frames: int | None
    seconds: float
    output: str
    error: str = ""
    notes: tuple[str, ...] = ()
    info: dict = field(default_factory=dict, compare=False)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def cells(self) -> list[str]:
        return [self.input, self.rig, self.status,
                "" if self.frames is None else str(self.frames), f"{self.seconds:.3f}",
                self.output, self.error]


# -- inputs ---------------------------------------------------------------------------------

def expand(specs: Iterable[str], *, is_unit: Callable[[Path], bool],
           wanted: Callable[[Path], bool]) -> list[tuple[Path, str]]:
    """The inputs that ``specs`` (files, folders, globs) name, as (path, as shown), in order,
    each once. A file named is taken as it is. A folder for which ``is_unit`` holds (a folder
    that a reader reads as one recording) is one input; any other folder gives its files for
    which ``wanted`` holds and its sub-folders for which ``is_unit`` does (hidden ones
    skipped). A glob gives its matches as if each were named. A spec naming nothing is
    refused."""
    out: dict[str, tuple[Path, str]] = {}

    def add(p: Path, shown: str) -> None:
        out.setdefault(os.path.realpath(p), (p, shown))

    for spec in specs:
        if os.path.exists(spec):
            matches = [spec]
        elif glob.has_magic(spec):
            matches = sorted(glob.glob(spec))
        else:
            matches = []
        if not matches:
            raise ImuRigError("this input names no file or folder", file=spec,
                              fix="check the path; quote a glob (\"trials/*.csv\") so that "
                                  "imurig expands it")
        for m in matches:
            p = Path(m)
            if not p.is_dir() or is_unit(p):
                add(p, m)
                continue
            for child in sorted(p.iterdir()):
                if child.name.startswith("."):
                    continue
                if (child.is_dir() and is_unit(child)) or (child.is_file() and wanted(child)):
                    add(child, str(child))
    return list(out.values())


def output_name(inp: Path, ext: str, rig: str | None = None) -> str:
    """``<input stem>[.<rig stem>]<ext>``: the rig's stem only when given (several rigs)."""
    stem = inp.stem if inp.is_file() else inp.name
    return stem + (f".{Path(rig).stem}" if rig else "") + ext


def check_unique_outputs(tasks: list[Task]) -> None:
    """Refuse two tasks writing one output (two inputs of one stem in different folders)."""
    seen: dict[str, Task] = {}
    for t in tasks:
        if t.output in seen:
            raise ImuRigError(f"two inputs would write the same output {Path(t.output).name}: "
                              f"{seen[t.output].shown_input} and {t.shown_input}", file=t.output,
                              fix="run a batch per folder (a separate -o for each), or rename "
                                  "one of the inputs")
        seen[t.output] = t


def _newest(path: str) -> float:
    """The latest modification time of a file, or of a folder and the files directly in it."""
    p = Path(path)
    times = [p.stat().st_mtime]
    if p.is_dir():
        times += [c.stat().st_mtime for c in p.iterdir() if c.is_file()]
    return max(times)


def is_done(task: Task) -> bool:
    """The output exists and is newer than the input and the rig file (``--resume``)."""
    try:
        made = os.stat(task.output).st_mtime
        sources = [task.input] + ([task.rig] if task.rig and os.path.exists(task.rig) else [])
        return all(made > _newest(s) for s in sources)
    except OSError:
        return False


# -- the summary ----------------------------------------------------------------------------

def write_summary(outdir: Path, rows: list[Row]) -> Path:
    """``OUTDIR/summary.csv``: :data:`COLUMNS`, one row per task, written atomically."""
    from .io.atomic import write_text

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in rows:
        w.writerow(r.cells())
    return write_text(outdir / SUMMARY, buf.getvalue())


def read_summary(outdir: Path) -> dict[str, dict]:
    """The previous ``summary.csv``'s rows by output (empty when there is none or it is not
    one): what ``--resume`` carries over for the tasks it skips."""
    try:
        with open(outdir / SUMMARY, encoding="utf-8", newline="") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeError, csv.Error):
        return {}
    return {r["output"]: r for r in rows if isinstance(r, dict) and r.get("output")}


def carried(task: Task, previous: dict[str, dict]) -> Row:
    """The row of a task ``--resume`` skips: the previous summary's, else ok without counts."""
    old = previous.get(task.shown_output, {})
    try:
        frames = int(old.get("frames") or "")
    except ValueError:
        frames = None
    try:
        seconds = float(old.get("seconds") or 0.0)
    except ValueError:
        seconds = 0.0
    return Row(task.shown_input, task.shown_rig, "ok", frames, seconds, task.shown_output)


def table(rows: list[Row]) -> str:
    """The summary as aligned text columns (input, rig, status, frames, seconds, error)."""
    head = ["input", "rig", "status", "frames", "seconds", "error"]
    body = [[r.input, r.rig, r.status, "" if r.frames is None else str(r.frames),
             f"{r.seconds:.2f}", r.error] for r in rows]
    if not any(r.rig for r in rows):
        head.pop(1)
        body = [b[:1] + b[2:] for b in body]
    widths = [max(len(x) for x in col) for col in zip(head, *body, strict=False)]
    widths[-1] = 0  # the error, last, is not padded
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(line, widths, strict=True)).rstrip()
                     for line in [head, *body])


# -- running --------------------------------------------------------------------------------

def one_line(e: BaseException) -> str:
    """An error as one line: an ImuRigError's message and fix, anything else its type too."""
    if isinstance(e, ImuRigError):
        text = e.message + (f" (fix: {e.fix})" if e.fix else "")
    else:
        text = f"internal error: {type(e).__name__}: {e}"
    return " ".join(text.split())


def guarded(fn: Callable[[Task], dict], task: Task) -> Row:
    """``fn(task)`` as a :class:`Row`: its time, and any exception as the failed row's one
    line (never raised: one broken input fails its own row only)."""
    t0 = time.perf_counter()
    try:
        got = fn(task) or {}
    except Exception as e:  # noqa: BLE001 - every failure is the row's, reported in it
        return Row(task.shown_input, task.shown_rig, "failed", None,
                   time.perf_counter() - t0, task.shown_output, one_line(e))
    return Row(task.shown_input, task.shown_rig, "ok", got.get("frames"),
               time.perf_counter() - t0, task.shown_output, "",
               tuple(got.get("notes", ())), dict(got.get("info", {})))


def dask_available() -> bool:
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


class Interrupted(Exception):
    """Ctrl-C during a batch: ``rows`` the tasks that had finished."""

    def __init__(self, rows: list[Row]):
        super().__init__("interrupted")
        self.rows = rows


def run_tasks(fn: Callable[[Task], dict], tasks: list[Task], *, scheduler: str | None = None,
              workers: int | None = None, say: Callable[[str], None] = print) -> list[Row]:
    """Run every task (module docstring) and return their rows in the tasks' order; ``say``
    tells where they run. Raises :class:`Interrupted` on Ctrl-C, after cleaning up."""
    if not tasks:
        return []
    if not dask_available():
        if scheduler:
            raise ImuRigError("--scheduler needs Dask, which is not installed",
                              fix=f"{INSTALL} (on the workers too), or drop --scheduler")
        say(f"Dask is not installed: running {len(tasks)} task(s) in this process, one after "
            f"another ({INSTALL} runs them in parallel)")
        return _run_here(fn, tasks)
    return _run_dask(fn, tasks, scheduler, workers, say)


def _run_here(fn, tasks: list[Task]) -> list[Row]:
    rows: dict[int, Row] = {}
    started = time.time()
    bar = progress.bar(total=len(tasks), desc="batch", unit="task")
    was = progress.enabled()
    progress.enable(False)  # a task's own step bars would draw over the batch's
    try:
        for i, t in enumerate(tasks):
            rows[i] = guarded(fn, t)
            bar.update(1)
    except KeyboardInterrupt:  # the task's atomic write removed its temporary file
        raise Interrupted(_finished(tasks, rows, started)) from None
    finally:
        progress.enable(was)
        bar.close()
    return [rows[i] for i in range(len(tasks))]


def _finished(tasks: list[Task], rows: dict[int, Row], started: float) -> list[Row]:
    """After Ctrl-C: the rows of the tasks that finished, including those whose output was
    written (complete: atomic) after ``started`` but whose result had not come back."""
    for i, t in enumerate(tasks):
        if i not in rows and _written_since(t.output, started):
            rows[i] = Row(t.shown_input, t.shown_rig, "ok", None, 0.0, t.shown_output)
    return [rows[i] for i in sorted(rows)]


def _quiet_dask() -> None:
    # a cluster closing while tasks run logs connection errors that are not the user's concern
    for name in ("distributed", "tornado", "bokeh"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


def _connect(scheduler: str | None, workers: int | None, n_tasks: int, say):
    """(client, cluster or None) for ``scheduler`` or a new LocalCluster."""
    import distributed

    _quiet_dask()
    if scheduler is None:
        n = workers or min(default_workers(), n_tasks)
        # the worker processes inherit an ignored SIGINT: a Ctrl-C at the terminal reaches
        # the whole process group, and this process, not each worker, stops the batch
        main = threading.current_thread() is threading.main_thread()
        old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1,
                                               processes=True, dashboard_address=None,
                                               silence_logs=logging.CRITICAL)
        finally:
            if main:
                signal.signal(signal.SIGINT, old)
        say(f"running {n_tasks} task(s) on a local Dask cluster of {n} worker process(es)")
        return distributed.Client(cluster), cluster
    def unreachable(why: str) -> ImuRigError:
        return ImuRigError(f"cannot reach the Dask scheduler at {scheduler} ({why})",
                           expected="the address `dask scheduler` prints, tcp://HOST:8786",
                           fix="start the scheduler and its workers (dask scheduler; dask "
                               "worker tcp://HOST:8786), or check the address")

    _knock(scheduler, unreachable)
    try:
        client = distributed.Client(scheduler, timeout=30)
    except (OSError, TimeoutError, ValueError) as e:
        raise unreachable(" ".join(str(e).split()) or type(e).__name__) from None
    need = workers or 1
    try:
        client.wait_for_workers(need, timeout=60)
    except (OSError, TimeoutError) as e:
        client.close()
        raise ImuRigError(f"the Dask scheduler at {scheduler} has fewer than {need} worker(s) "
                          f"after 60 s ({one_line(e)})",
                          fix=f"start workers: dask worker {scheduler}") from None
    n = len(client.scheduler_info(n_workers=-1).get("workers", {}))
    say(f"running {n_tasks} task(s) on the Dask cluster at {scheduler} ({n} worker(s))")
    return client, None


def _knock(scheduler: str, unreachable) -> None:
    """A refused or unanswered TCP connection to ``tcp://host:port`` told at once (Dask itself
    retries for its whole timeout); other address schemes are left to Dask."""
    import socket
    from urllib.parse import urlsplit

    try:
        parts = urlsplit(scheduler)
        host, port = parts.hostname, parts.port
    except ValueError as e:
        raise unreachable(f"not an address: {e}") from None
    if parts.scheme != "tcp" or not host or not port:
        return
    try:
        socket.create_connection((host, port), timeout=10).close()
    except OSError as e:
        raise unreachable(e.strerror or type(e).__name__) from None


def _run_dask(fn, tasks: list[Task], scheduler, workers, say) -> list[Row]:
    import distributed

    started = time.time()
    client, cluster = _connect(scheduler, workers, len(tasks), say)
    rows: dict[int, Row] = {}
    futures = {}
    bar = progress.bar(total=len(tasks), desc="batch", unit="task")
    try:
        if scheduler is not None:
            check_shared_paths(client, tasks, scheduler)
        token = secrets.token_hex(4)
        for i, t in enumerate(tasks):
            f = client.submit(guarded, fn, t, key=f"imurig-batch-{token}-{i}", pure=False,
                              retries=0)
            futures[f] = i
        for f in distributed.as_completed(list(futures)):
            i = futures[f]
            try:
                rows[i] = f.result()
            except Exception as e:  # noqa: BLE001 - a worker lost mid-task: that row failed
                t = tasks[i]
                rows[i] = Row(t.shown_input, t.shown_rig, "failed", None, 0.0, t.shown_output,
                              "the Dask worker running it failed: " + one_line(e))
            bar.update(1)
    except KeyboardInterrupt:
        bar.close()
        _stop(client, cluster, list(futures))
        _sweep(tasks)
        raise Interrupted(_finished(tasks, rows, started)) from None
    bar.close()
    _stop(client, cluster, [])
    return [rows[i] for i in range(len(tasks))]


def _written_since(path: str, since: float) -> bool:
    try:
        return os.stat(path).st_mtime >= since
    except OSError:
        return False


def _stop(client, cluster, futures) -> None:
    try:
        if futures:
            client.cancel(futures, force=True)
        client.close(timeout=10)
        if cluster is not None:
            cluster.close(timeout=10)
    except Exception:  # noqa: BLE001 - stopping: whatever is left dies with the process
        pass


def _sweep(tasks: list[Task]) -> None:
    """Remove the temporary files of outputs a stopped worker was writing (io/atomic names
    them ``.imurig-tmp-<random>-<output name>`` beside the output); the outputs themselves
    are complete or absent."""
    from .io.atomic import _NAME_MAX, TMP_PREFIX

    for t in tasks:
        out = Path(t.output)
        # tempfile's random part is eight characters: "*" could take another output's name
        for tmp in glob.glob(glob.escape(str(out.parent / TMP_PREFIX)) + "?" * 8 + "-"
                             + glob.escape(out.name[-_NAME_MAX:])):
            try:
                os.unlink(tmp)
            except OSError:
                pass


# -- a cluster's view of the paths ----------------------------------------------------------

def probe(paths: list[str], token_file: str, token: str) -> list[str]:
    """Run on each worker: what it cannot see of ``paths`` and whether it reads ``token``
    back from ``token_file`` (the output folder as the client sees it) and may write there."""
    problems = [f"cannot see {p}" for p in paths if not os.path.exists(p)]
    try:
        with open(token_file, encoding="utf-8") as f:
            same = f.read() == token
    except OSError:
        same = False
    folder = os.path.dirname(token_file)
    if not same:
        problems.append(f"does not see the output folder {folder} that this machine sees "
                        "(another file system there, or none)")
    elif not os.access(folder, os.W_OK | os.X_OK):
        problems.append(f"may not write into the output folder {folder}")
    return problems


def check_shared_paths(client, tasks: list[Task], scheduler: str) -> None:
    """Ask every worker (:func:`probe`) whether it sees the inputs, the rigs and the output
    folder; refuse the batch, naming the worker and the paths, when one does not."""
    from .io.atomic import write_text

    folder = Path(tasks[0].output).parent
    token = secrets.token_hex(16)
    marker = folder / f".imurig-batch-probe-{token[:8]}"
    paths = sorted({t.input for t in tasks} | {t.rig for t in tasks if t.rig and
                                                os.path.isabs(t.rig)}
                   | {v for t in tasks for v in t.options.values()
                      if isinstance(v, str) and os.path.isabs(v)})
    write_text(marker, token)
    try:
        answers = client.run(probe, paths, str(marker), token)
    except Exception as e:  # noqa: BLE001 - e.g. imurig missing on a worker
        raise ImuRigError(f"the workers of {scheduler} cannot run imurig's path check "
                          f"({one_line(e)})",
                          fix="install imurig (the same version) where the workers run: "
                              f"{INSTALL}") from None
    finally:
        try:
            marker.unlink()
        except OSError:
            pass
    bad = {w: p for w, p in answers.items() if p}
    if bad:
        worker, problems = next(iter(bad.items()))
        more = f" ({len(problems) - 3} more)" if len(problems) > 3 else ""
        raise ImuRigError(f"{len(bad)} of {len(answers)} Dask worker(s) do not see the "
                          f"batch's files; {worker} " + "; ".join(problems[:3]) + more,
                          expected="inputs, rigs and -o on a path every worker sees, the same "
                                   "as here (a shared or network file system)",
                          fix="put them on a shared file system mounted at the same path on "
                              "every worker, or run the batch without --scheduler")
