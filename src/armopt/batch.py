"""``armopt batch``: many problems, in parallel, resumable, on local processes or Dask.

Each problem is keyed by a hash of its content (the parsed problem, the
options that change its answer, armopt's version); a second run with the same
inputs reuses what is already in ``DIR/NAME/summary.json`` with the same key.
``DIR/batch.csv`` gets one row per problem as each finishes (flushed, so an
interrupted or crashed batch leaves a valid file); ``DIR/batch.json`` the counts
and timings.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import os
import signal
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
import multiprocessing

from . import __version__
from .errors import ArmoptError
from .sweep import Point, load_points

BASE_COLUMNS = [
    "name", "status", "cost", "duration", "solve_time_s", "iterations",
    "success", "effort", "build_time_s", "method", "intervals", "solver",
    "max_defect", "max_violation", "replay_error", "source", "content_hash", "reused", "error",
]
TRACK_COLUMNS = ["track_kind", "track_rms_error_m", "track_max_error_m", "track_final_error_m", "track_failed"]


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


def collect(paths) -> list[Point]:
    """Problem files, folders of them (``*.yaml``, recursively) and sweep files, as points."""
    points = []
    for path in map(Path, paths):
        if path.is_dir():
            files = sorted(p for p in path.rglob("*.y*ml") if p.suffix in (".yaml", ".yml"))
            for file in files:
                points.extend(load_points(file))
        else:
            points.extend(load_points(path))
    seen: dict[str, int] = {}
    unique = []
    for point in points:  # two problems may not share a folder
        count = seen.get(point.name, 0)
        seen[point.name] = count + 1
        unique.append(point if count == 0 else dataclasses.replace(point, name=f"{point.name}__{count + 1}"))
    return unique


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
    if problem is not None:
        payload["problem"].pop("source", None)
        payload["problem"]["name"] = point.name
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _row(point: Point, summary: dict | None, tracking: list | None, digest: str, reused: bool) -> dict:
    row = {"name": point.name, "source": point.source, "content_hash": digest, "reused": reused}
    if summary is None:
        row.update(status="unreachable" if point.unreachable else "input-error", success=False, error=point.error)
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
    for key, value in point.values:
        row[key] = value if not isinstance(value, (list, tuple)) else ",".join(map(str, value))
    return row


# ---------------------------------------------------------------------- worker side
_LAST_PLAN: dict = {}


def _ignore_interrupts():
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_point(point: Point, out: str, options: Options, digest: str) -> dict:
    """Solve one point and write its folder; returns its CSV row. Runs in a worker."""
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


# ---------------------------------------------------------------------- the batch
@dataclass
class BatchResult:
    rows: list = field(default_factory=list)
    counts: dict = field(default_factory=dict)
    wall_time_s: float = 0.0
    interrupted: bool = False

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
    if summary.get("content_hash") != digest:
        return None
    tracking = None
    if (folder / "tracking.json").exists():
        try:
            tracking = json.loads((folder / "tracking.json").read_text())
        except ValueError:
            return None
    return summary, tracking


def run_batch(paths, out="results", jobs: int | None = None, options: Options = Options(), progress: bool = True,
              scheduler: str | None = None, dask: bool = False, figures: bool | None = None) -> BatchResult:
    """Run every problem of ``paths`` and write ``out/batch.csv`` and ``out/batch.json``."""
    started = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    points = collect(paths)
    if figures is None:
        figures = len(points) <= 20  # figures cost ~0.4 s a problem: off for big sweeps
    options = dataclasses.replace(options, figures=figures)
    jobs = jobs or os.cpu_count() or 1
    swept = list(dict.fromkeys(k for p in points for k, _ in p.values))
    columns = BASE_COLUMNS + (TRACK_COLUMNS if options.track else []) + swept
    result = BatchResult(counts={"total": len(points), "solved": 0, "failed": 0, "input_error": 0, "unreachable": 0, "reused": 0})
    bar = _Progress(len(points), progress)

    csv_path = out / "batch.csv"
    stream = csv_path.open("w", newline="")
    writer = csv.DictWriter(stream, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    stream.flush()

    def record(row):
        clean = {k: ("" if isinstance(v, float) and v != v else v) for k, v in row.items()}
        writer.writerow(clean)
        stream.flush()
        result.rows.append(row)
        if row["status"] == "unreachable":  # expected in a goal grid: counted, summarised once
            result.counts["unreachable"] += 1
        elif row["status"] == "input-error":
            print(f"armopt: error: {row['error']}", file=sys.stderr)
            result.counts["input_error"] += 1
        elif row.get("success") in (True, "True"):
            result.counts["solved"] += 1
        else:
            result.counts["failed"] += 1
        result.counts["reused"] += bool(row.get("reused"))
        bar.update(result.counts)

    todo = []
    for point in points:
        digest = content_hash(point, options)
        if point.problem is None:
            record(_row(point, None, None, digest, False))
            continue
        previous = _reusable(out / point.name, digest)
        if previous is not None:
            record(_row(point, previous[0], previous[1], digest, True))
            continue
        todo.append((point, digest))

    try:
        if dask or scheduler:
            _run_dask(todo, out, options, jobs, scheduler, record)
        elif jobs == 1:
            for point, digest in todo:
                record(run_point(point, str(out), options, digest))
        else:
            _run_local(todo, out, options, jobs, record)
    except KeyboardInterrupt:
        result.interrupted = True
    finally:
        stream.close()
        bar.close()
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
            "swept": swept,
        },
    )
    return result


def _run_local(todo, out, options, jobs, record):
    context = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
    # Each worker keeps its built solvers, so it builds each structure once; at
    # most two problems a worker are in flight, so Ctrl-C has little to cancel.
    with ProcessPoolExecutor(jobs, mp_context=context, initializer=_ignore_interrupts) as pool:
        pending = set()
        queue = list(todo)
        try:
            while queue or pending:
                while queue and len(pending) < 2 * jobs:
                    point, digest = queue.pop(0)
                    pending.add(pool.submit(run_point, point, str(out), options, digest))
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    record(future.result())
        except KeyboardInterrupt:
            for future in pending:
                future.cancel()
            pool.shutdown(wait=True, cancel_futures=True)
            raise


def _run_dask(todo, out, options, jobs, scheduler, record):
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise SystemExit("armopt: error: --dask and --scheduler need the dask extra: pip install 'armopt[dask]'") from None
    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    try:
        futures = [client.submit(run_point, point, str(out), options, digest, pure=False) for point, digest in todo]
        for future in as_completed(futures):
            record(future.result())
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
