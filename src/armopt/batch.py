"""``armopt batch``: many problems, in parallel, resumable, on local processes or Dask.

Each problem is keyed by a hash of its content (the parsed problem, the
options that change its answer, armopt's version); a second run with the same
inputs reuses what is already in ``DIR/NAME/summary.json`` with the same key.
``DIR/batch.csv`` gets one row per problem as each finishes (flushed, so an
interrupted or crashed batch leaves a valid file); ``DIR/batch.json`` the counts
and timings.

Nothing one problem does can stop the rest: a bad file, sweep or name is an
input-error row; a solve that runs past ``Options.time_limit_s`` has its worker
killed and a ``time-limit`` row; a worker that dies gets a row and a successor.
Only one batch writes into a folder at a time (a lock file), sweeps are made one
point at a time, and SIGTERM stops a batch as Ctrl-C does.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import multiprocessing
import os
import signal
import sys
import time
from dataclasses import dataclass, field
from multiprocessing.connection import wait as wait_for
from pathlib import Path

from . import __version__
from .workers import die_with_parent
from .errors import ArmoptError, BatchError
from .problem import MAX_NAME_BYTES, display_path, excerpt
from .sweep import MAX_POINTS, Point, Sweep, iter_points, open_path

BASE_COLUMNS = [
    "name", "status", "cost", "duration", "solve_time_s", "iterations",
    "success", "effort", "build_time_s", "method", "intervals", "solver",
    "max_defect", "max_violation", "replay_error", "source", "content_hash", "reused", "error",
]
TRACK_COLUMNS = ["track_kind", "track_rms_error_m", "track_max_error_m", "track_final_error_m", "track_failed"]

#: Default wall time [s] one problem may take in a batch (build, solve, tracking, figures).
TIME_LIMIT_S = 300.0
#: The lock file that keeps a second batch out of an output folder.
LOCK_NAME = ".armopt-batch.lock"
#: Names a problem may not take in a batch: its folder would be one of the batch's own files.
RESERVED_NAMES = {"batch.csv", "batch.json", "effort_map.png", "effort_duration.png", "index.html", "report.html"}


@dataclass(frozen=True)
class Options:
    solver: str | None = None
    starts: int | None = None
    #: ``global`` / ``local`` for every problem; None: each problem's search.mode
    mode: str | None = None
    seed: int | None = None
    track: bool = False
    figures: bool = False
    warm_start: bool = False
    jit: bool = False
    #: wall time [s] per problem before its worker is stopped and a time-limit row recorded
    time_limit_s: float = TIME_LIMIT_S


# ---------------------------------------------------------------------- inputs
@dataclass
class Inputs:
    """What a batch will run, sized but not expanded: ``items`` are Points and Sweeps."""

    items: list
    total: int
    swept: list

    def points(self):
        """Every point, one at a time, with names unique among each other."""
        taken: set[str] = set()
        for item in self.items:
            for point in iter_points(item) if isinstance(item, Sweep) else (item,):
                yield _unique(point, taken)


def _unique(point: Point, taken: set) -> Point:
    """Two problems may not share a folder: a repeated name gets ``__2``, ``__3``, ...,
    checked against every name taken so far (a real ``x__2`` included)."""
    name, count = point.name, 1
    while name.casefold() in taken:  # casefold: a case-insensitive disk would merge them
        count += 1
        name = f"{point.name}__{count}"
    taken.add(name.casefold())
    if name == point.name:
        return point
    if len(name.encode()) > MAX_NAME_BYTES + 16:
        return dataclasses.replace(point, name=name, problem=None, error=f"{point.source}: name: too long to make unique")
    if point.problem is not None:
        return dataclasses.replace(point, name=name, problem=point.problem.with_changes(name=name))
    return dataclasses.replace(point, name=name)


def problem_files(folder: Path) -> tuple[list[Path], list[Point]]:
    """``*.yaml`` and ``*.yml`` under ``folder``, sorted; symlinked folders are not
    followed (a loop would never end); an unreadable folder is an error point."""
    files, errors = [], []

    def unreadable(error):
        where = display_path(error.filename or folder)
        errors.append(Point(Path(where).name or "folder", where, (), None, f"{where}: cannot read: {error.strerror or error}"))

    for root, dirs, names in os.walk(folder, onerror=unreadable, followlinks=False):
        dirs.sort()
        files.extend(Path(root) / n for n in sorted(names) if n.endswith((".yaml", ".yml")))
    return sorted(files), errors


def gather(paths, max_problems: int = MAX_POINTS) -> Inputs:
    """Problem files, folders of them (``*.yaml``, recursively) and sweep files,
    sized. More than ``max_problems`` points in all is one BatchError."""
    items = []
    for raw in paths:
        if not str(raw):  # Path("") would be the current folder
            items.append(Point("empty_path", repr(""), (), None, "'': no such file (an empty path)"))
            continue
        path = Path(raw)
        try:
            is_dir = path.is_dir()
        except OSError:
            is_dir = False
        if is_dir:
            files, errors = problem_files(path)
            items.extend(errors)
            for file in files:
                items.extend(open_path(file, max_problems))
        else:
            items.extend(open_path(path, max_problems))
    total = sum(item.size if isinstance(item, Sweep) else 1 for item in items)
    if total > max_problems:
        raise BatchError(f"{total:,} problems is over the limit of {max_problems:,} (raise it with --max-problems)")
    if total == 0:
        raise BatchError("no problem files found in " + ", ".join(display_path(p) for p in paths))
    swept = list(dict.fromkeys(k for item in items if isinstance(item, Sweep) for k in item.keys))
    return Inputs(items, total, swept)


def collect(paths, max_problems: int = MAX_POINTS) -> list[Point]:
    """Problem files, folders of them (``*.yaml``, recursively) and sweep files, as points."""
    return list(gather(paths, max_problems).points())


def content_hash(point: Point, options: Options) -> str:
    problem = point.problem
    payload = {
        "problem": dataclasses.asdict(problem) if problem is not None else point.error,
        "solver": options.solver,
        "starts": options.starts,
        "mode": options.mode,
        "seed": options.seed,
        "track": options.track,
        "version": __version__,
    }
    if options.jit:  # compiled functions give the same plan; a run with them is still its own
        payload["jit"] = True
    if problem is not None and problem.transcription.method == "hermite-simpson" and problem.transcription.form == "auto":
        # auto's form follows whether this machine compiles (armopt.localsolve.compressed),
        # and the two forms can end in different optima
        from .localsolve import compiles

        payload["compiles"] = compiles(problem)
    if problem is not None:
        payload["problem"].pop("source", None)
        payload["problem"]["name"] = point.name
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def swept_columns(swept) -> dict:
    """The column of each swept key: the key itself, or ``sweep.KEY`` where the key
    is also a result column (``duration``), so the solved value keeps its own column."""
    taken = set(BASE_COLUMNS) | set(TRACK_COLUMNS)
    return {key: (f"sweep.{key}" if key in taken else key) for key in swept}


def _cell(value):
    if isinstance(value, (list, tuple)):
        return ",".join(map(str, value))
    if isinstance(value, dict):
        return json.dumps(value, sort_keys=True, default=str)
    return value


def _row(point: Point, summary: dict | None, tracking: list | None, digest: str, reused: bool, status: str = "input-error") -> dict:
    row = {"name": point.name, "source": point.source, "content_hash": digest, "reused": reused}
    if summary is None:
        row.update(status="unreachable" if point.unreachable else status, success=False, error=point.error)
    else:
        for key in BASE_COLUMNS:
            if key in summary and key not in row:
                row[key] = summary[key]
    if tracking:
        first = tracking[0]
        row.update(
            track_kind=first.get("kind"),
            track_rms_error_m=first.get("rms_error_m"),
            track_max_error_m=first.get("max_error_m"),
            track_final_error_m=first.get("final_error_m"),
            track_failed=sum(1 for r in tracking if r.get("status") == "failed"),  # controllers that fail
        )
    columns = swept_columns([k for k, _ in point.values])
    for key, value in point.values:
        row[columns[key]] = _cell(value)
    return row


def _failure(point: Point, digest: str, status: str, message: str) -> dict:
    return _row(dataclasses.replace(point, error=message), None, None, digest, reused=False, status=status)


# ---------------------------------------------------------------------- worker side
_LAST_PLAN: dict = {}


def _ignore_interrupts():
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_point(point: Point, out: str, options: Options, digest: str) -> dict:
    """Solve one point and write its folder; returns its CSV row. Runs in a worker.

    Never raises for one problem's trouble: a folder that cannot be written is an
    input-error row, anything unexpected an ``error`` row."""
    try:
        return _run_point(point, out, options, digest)
    except OSError as error:
        where = display_path(error.filename or Path(out) / point.name)
        return _failure(point, digest, "input-error", f"{where}: cannot write: {error.strerror or error}")
    except MemoryError:
        return _failure(point, digest, "error", f"{point.source}: out of memory")
    except Exception as error:  # a bug for us to fix: recorded, and the batch goes on
        return _failure(point, digest, "error", f"{point.source}: internal error: {error.__class__.__name__}: {excerpt(str(error))}")


def _run_point(point: Point, out: str, options: Options, digest: str) -> dict:
    from .planner import solve
    from .results import write_json, write_plan

    problem = point.problem.with_jit() if options.jit else point.problem
    warm = _LAST_PLAN.get("plan") if options.warm_start else None
    # Each structure is solved many times here, which repays fatrop's longer build.
    try:
        plan = solve(
            problem, solver=options.solver, starts=options.starts, mode=options.mode, seed=options.seed, workers=1, warm_start=warm, reuse=True
        )
    except ArmoptError as error:  # found only when building (jit without a compiler): this point's input error
        return _row(dataclasses.replace(point, error=str(error)), None, None, digest, reused=False)
    if plan.success:
        _LAST_PLAN["plan"] = plan
    folder = Path(out) / point.name
    summary = write_plan(plan, folder, {"content_hash": digest})
    tracking = None
    if options.track and plan.success:
        from .tracking import track

        tracking = [r.to_dict() for r in track(plan)]
        write_json(folder / "tracking.json", tracking)
    if options.figures:
        from .plots import plot_plan

        plot_plan(plan, folder)
    return _row(point, summary, tracking, digest, reused=False)


def _worker_main(conn, out: str, options: Options, parent: int, close: tuple) -> None:
    """A batch worker: problems in through ``conn``, rows back, until told to stop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the process group; the batch decides
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGALRM, signal.SIG_DFL)  # an alarm ends the process, even inside a solver's C loop
    for fd in close:
        try:
            os.close(fd)  # the lock is the batch's own, not held by its workers
        except OSError:
            pass
    die_with_parent(parent)
    from .workers import mark_bounded

    mark_bounded(options.time_limit_s)  # killed at the batch's time limit: fatrop solves right here
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        point, digest = task
        # A backstop for the batch's own timer, should the batch itself be stopped.
        signal.alarm(int(math.ceil(options.time_limit_s * 2)) + 30)
        row = run_point(point, out, options, digest)
        signal.alarm(0)
        try:
            conn.send(row)
        except (BrokenPipeError, OSError):
            return


class _Worker:
    def __init__(self, context, out, options, close):
        self.conn, child = context.Pipe()
        self.process = context.Process(target=_worker_main, args=(child, str(out), options, os.getpid(), close), daemon=True)
        self.process.start()
        child.close()
        self.task = None  # (point, digest) in flight
        self.started = 0.0

    def give(self, point, digest):
        self.conn.send((point, digest))
        self.task, self.started = (point, digest), time.monotonic()

    def stop(self, kill=False):
        try:
            if kill:
                self.process.kill()
            elif self.process.is_alive():
                self.conn.send(None)
        except (OSError, ValueError):
            pass
        self.process.join(timeout=5)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(timeout=5)
        self.conn.close()


def _run_workers(tasks, out, options, jobs, record, stopped, close):
    """Run ``tasks`` (an iterator of (point, digest)) on ``jobs`` worker processes
    that keep their built solvers; a worker past the time limit is killed, its
    problem recorded as ``time-limit``, and a fresh worker takes its place."""
    context = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
    workers = [_Worker(context, out, options, close) for _ in range(jobs)]
    limit = options.time_limit_s
    tasks = iter(tasks)
    exhausted = False
    ahead = None  # the next task, read (parsed, hashed, checked for reuse) while the workers solve

    def take():
        nonlocal ahead, exhausted
        task, ahead = ahead, None
        if task is None and not exhausted:
            task = next(tasks, None)
            exhausted = task is None
        return task

    try:
        while not stopped():
            for index, worker in enumerate(workers):
                if worker.task is None:
                    task = take()
                    if task is None:
                        continue
                    try:
                        worker.give(*task)
                    except (BrokenPipeError, OSError):  # it died while idle (the OOM killer, a stray kill)
                        worker.stop(kill=True)
                        workers[index] = worker = _Worker(context, out, options, close)
                        worker.give(*task)
            busy = [w for w in workers if w.task is not None]
            if not busy:
                break
            if ahead is None and not exhausted:
                # A worker that finishes gets its next problem at once, not
                # after the parent has read it (about 0.4 ms of a 15 ms problem).
                ahead = next(tasks, None)
                exhausted = ahead is None
            now = time.monotonic()
            soonest = min(w.started + limit for w in busy)
            ready = wait_for([w.conn for w in busy], timeout=max(0.0, min(0.2, soonest - now)))
            for index, worker in enumerate(workers):
                if worker.task is None:
                    continue
                point, digest = worker.task
                if worker.conn in ready:
                    try:
                        row = worker.conn.recv()
                    except (EOFError, OSError):
                        code = worker.process.exitcode
                        worker.process.join(timeout=5)
                        code = worker.process.exitcode if code is None else code
                        how = f"signal {-code}" if code is not None and code < 0 else f"exit code {code}"
                        record(_failure(point, digest, "error", f"{point.source}: the worker solving it died ({how})"))
                        worker.stop(kill=True)
                        workers[index] = _Worker(context, out, options, close)
                        continue
                    worker.task = None
                    record(row)
                elif time.monotonic() - worker.started > limit:
                    worker.stop(kill=True)
                    record(_failure(point, digest, "time-limit",
                                    f"{point.source}: no answer within the time limit of {limit:g} s (--time-limit); stopped"))
                    workers[index] = _Worker(context, out, options, close)
    finally:
        for worker in workers:
            worker.stop(kill=worker.task is not None)


# ---------------------------------------------------------------------- the batch
@dataclass
class BatchResult:
    rows: list = field(default_factory=list)
    counts: dict = field(default_factory=dict)
    wall_time_s: float = 0.0
    interrupted: bool = False
    #: the signal that stopped the batch (SIGINT for Ctrl-C, SIGTERM), if any
    signal: int | None = None

    @property
    def exit_code(self) -> int:
        if self.counts.get("input_error"):
            return 2
        if self.counts.get("failed"):
            return 1
        return 0


class _Progress:
    def __init__(self, total: int, enabled: bool):
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="problem", dynamic_ncols=True, file=sys.stderr)

    def update(self, counts, n=1):
        if self.bar is not None:
            self.bar.set_postfix(solved=counts["solved"], failed=counts["failed"], input_errors=counts["input_error"], refresh=False)
            self.bar.update(n)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _reusable(folder: Path, digest: str):
    try:
        summary = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(summary, dict) or summary.get("content_hash") != digest:
        return None
    tracking = None
    try:
        if (folder / "tracking.json").exists():
            tracking = json.loads((folder / "tracking.json").read_text())
    except (OSError, ValueError):
        return None
    return summary, tracking


def lock_folder(out: Path):
    """Hold ``out``'s lock for this process; a BatchError if another batch holds it.
    The kernel drops the lock when the process ends, however it ends."""
    path = out / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        return fd
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        try:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip()
        except OSError:
            holder = ""
        os.close(fd)
        who = f" (pid {holder})" if holder.isdigit() else ""
        raise BatchError(f"{display_path(out)}: another armopt batch is writing to this folder{who}; wait for it, or choose another --out") from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, str(os.getpid()).encode(), 0)
    return fd


class _Signals:
    """SIGINT (Ctrl-C) and SIGTERM set a flag that the batch checks between steps,
    instead of raising wherever the main process happens to be (inside a lock, a
    write): the batch stops, keeps every finished row and says it was interrupted."""

    def __init__(self):
        self.received = None
        self.previous = {}

    def __enter__(self):
        import threading

        if threading.current_thread() is threading.main_thread():
            for number in (signal.SIGINT, signal.SIGTERM):
                self.previous[number] = signal.signal(number, self._handle)
        return self

    def _handle(self, number, frame):
        self.received = self.received or number

    def __exit__(self, *exc):
        for number, handler in self.previous.items():
            signal.signal(number, handler)
        return False

    def __call__(self) -> bool:
        return self.received is not None


def run_batch(paths, out="results", jobs: int | None = None, options: Options = Options(), progress: bool = True,
              scheduler: str | None = None, dask: bool = False, figures: bool | None = None,
              max_problems: int = MAX_POINTS) -> BatchResult:
    """Run every problem of ``paths`` and write ``out/batch.csv`` and ``out/batch.json``."""
    started = time.perf_counter()
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise BatchError(f"jobs: expected a whole number >= 1, got {excerpt(jobs)}")
    if not (isinstance(options.time_limit_s, (int, float)) and math.isfinite(options.time_limit_s) and options.time_limit_s > 0):
        raise BatchError(f"time_limit_s: expected a finite number > 0, got {excerpt(options.time_limit_s)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lock = lock_folder(out)
    try:
        with _Signals() as stopped:
            return _run_locked(paths, out, jobs, options, progress, scheduler, dask, figures, max_problems, started, lock, stopped)
    finally:
        os.close(lock)


def _run_locked(paths, out, jobs, options, progress, scheduler, dask, figures, max_problems, started, lock, stopped):
    inputs = gather(paths, max_problems)
    if figures is None:
        figures = inputs.total <= 20  # figures cost ~0.4 s a problem: off for big sweeps
    options = dataclasses.replace(options, figures=figures)
    jobs = jobs or os.cpu_count() or 1
    columns_of = swept_columns(inputs.swept)
    columns = BASE_COLUMNS + (TRACK_COLUMNS if options.track else []) + list(columns_of.values())
    result = BatchResult(counts={"total": inputs.total, "solved": 0, "failed": 0, "input_error": 0, "unreachable": 0, "reused": 0})
    bar = _Progress(inputs.total, progress)

    csv_path = out / "batch.csv"
    try:
        stream = csv_path.open("w", newline="")
        writer = csv.DictWriter(stream, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
        writer.writeheader()
        stream.flush()
    except OSError as error:
        _close_quietly(locals().get("stream"))
        raise OSError(error.errno, error.strerror, str(csv_path)) from None

    said: set = set()

    def record(row):
        clean = {k: ("" if isinstance(v, float) and v != v else v) for k, v in row.items()}
        try:
            writer.writerow(clean)
            stream.flush()
        except OSError as error:  # a full disk: say which file
            raise OSError(error.errno, error.strerror, str(csv_path)) from None
        result.rows.append(row)
        if row["status"] == "unreachable":  # expected in a goal grid: counted, summarised once
            result.counts["unreachable"] += 1
        elif row["status"] == "input-error":
            if row["error"] not in said:  # a sweep's points share a bad grid key's message: said once, each in batch.csv
                print(f"armopt: error: {row['error']}", file=sys.stderr)
                said.add(row["error"])
            result.counts["input_error"] += 1
        elif row.get("success") in (True, "True"):
            result.counts["solved"] += 1
        else:
            if row["status"] in ("error", "time-limit"):
                print(f"armopt: {row['status']}: {row['error']}", file=sys.stderr)
            result.counts["failed"] += 1
        result.counts["reused"] += bool(row.get("reused"))
        bar.update(result.counts)

    def tasks():
        """The points still to solve; input errors and reusable results are recorded on the way."""
        for point in inputs.points():
            if stopped():
                return
            digest = content_hash(point, options)
            if point.problem is None:
                record(_row(point, None, None, digest, False))
                continue
            if point.name.casefold() in RESERVED_NAMES or point.name.startswith("."):
                record(_row(dataclasses.replace(point, error=f"{point.source}: name: {point.name!r} is reserved for the batch's own files; rename it"),
                            None, None, digest, False))
                continue
            previous = _reusable(out / point.name, digest)
            if previous is not None:
                record(_row(point, previous[0], previous[1], digest, True))
                continue
            yield point, digest

    try:
        if dask or scheduler:
            _run_dask(tasks(), out, options, jobs, scheduler, record, stopped)
        else:
            _run_workers(tasks(), out, options, jobs, record, stopped, close=(lock,))
    except KeyboardInterrupt:  # a second Ctrl-C while stopping, or one outside the handler's reach
        stopped.received = stopped.received or signal.SIGINT
    finally:
        _close_quietly(stream)
        bar.close()
    result.interrupted = stopped()
    result.signal = stopped.received
    result.wall_time_s = time.perf_counter() - started
    from .results import write_json

    write_json(
        out / "batch.json",
        {
            "counts": result.counts,
            "interrupted": result.interrupted,
            "wall_time_s": result.wall_time_s,
            "problems_per_s": (result.counts["solved"] + result.counts["failed"] - result.counts["reused"]) / result.wall_time_s if result.wall_time_s else None,
            "jobs": jobs,
            "executor": "dask" if (dask or scheduler) else ("serial" if jobs == 1 else "processes"),
            "total_solve_time_s": sum(float(r.get("solve_time_s") or 0) for r in result.rows if not r.get("reused")),
            "total_build_time_s": sum(float(r.get("build_time_s") or 0) for r in result.rows if not r.get("reused")),
            "options": dataclasses.asdict(options),
            "swept": inputs.swept,
            "swept_columns": columns_of,
        },
    )
    return result


def _close_quietly(stream):
    """Close ``stream``; a flush that fails again (a full disk) was already reported."""
    if stream is not None:
        try:
            stream.close()
        except OSError:
            pass


def _run_dask(tasks, out, options, jobs, scheduler, record, stopped):
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise BatchError("--dask and --scheduler need the dask extra: pip install 'armopt[dask]'") from None
    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    limit = options.time_limit_s
    try:
        pending = {}  # future -> (point, digest, submitted)
        tasks = iter(tasks)
        exhausted = False
        while not stopped():
            while not exhausted and len(pending) < 2 * jobs:
                task = next(tasks, None)
                if task is None:
                    exhausted = True
                    break
                future = client.submit(run_point, task[0], str(out), options, task[1], pure=False)
                pending[future] = (*task, time.monotonic())
            if not pending:
                break
            done = [f for f in pending if f.done()]
            if not done:
                time.sleep(0.05)
            for future in done:
                point, digest, _ = pending.pop(future)
                try:
                    record(future.result())
                except Exception as error:  # a worker lost on the way
                    record(_failure(point, digest, "error", f"{point.source}: dask: {error.__class__.__name__}: {excerpt(str(error))}"))
            # Dask cannot stop a task stuck in C: record it and drop it (the worker finishes or is restarted).
            for future, (point, digest, submitted) in list(pending.items()):
                if time.monotonic() - submitted > limit * 2 + 30:
                    pending.pop(future)
                    future.cancel()
                    record(_failure(point, digest, "time-limit", f"{point.source}: no answer within the time limit of {limit:g} s on dask; abandoned"))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
