"""The ``armopt`` command line. It parses arguments and calls the library."""

from __future__ import annotations

import argparse
import errno
import math
import signal
import sys
import warnings
from pathlib import Path

from . import __version__
from .errors import ArmoptError, display_path
from .problem import MAX_SEED, MAX_STARTS, RATE_RANGE  # the file's search.seed, search.starts and tracking.rate_hz bounds

EXIT_OK, EXIT_FAILED, EXIT_INPUT = 0, 1, 2
EXIT_INTERRUPTED = {signal.SIGINT: 130, signal.SIGTERM: 143}  # 128 + the signal, as shells report it


# ---------------------------------------------------------------------- argument types
def _whole(low: int, high: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text[:40]!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must lie in [{low:,}, {high:,}], got {text[:40]}")
        return value

    return parse


def _positive(high: float, unit: str = ""):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text[:40]!r}") from None
        if not (math.isfinite(value) and 0 < value <= high):
            raise argparse.ArgumentTypeError(f"must be > 0 and <= {high:g}{unit}, got {text[:40]}")
        return value

    return parse


def _within(low: float, high: float, unit: str = ""):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text[:40]!r}") from None
        if not (math.isfinite(value) and low <= value <= high):
            raise argparse.ArgumentTypeError(f"must lie in [{low:g}, {high:g}]{unit}, got {text[:40]}")
        return value

    return parse


def _seed_list(text: str) -> tuple[int, ...]:
    """``0,1,2``: distinct whole seeds (each as ``--seed`` takes it), at most 16 of them."""
    seed = _whole(0, MAX_SEED)
    try:
        seeds = tuple(dict.fromkeys(seed(part) for part in text.split(",")))
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected seeds 0 to {MAX_SEED} separated by commas, got {text[:40]!r}") from None
    if len(seeds) > 16:
        raise argparse.ArgumentTypeError(f"at most 16 seeds, got {len(seeds)}")
    return seeds


def _folder(text: str) -> str:
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a folder, got an empty path")
    return text


def _path(text: str) -> str:
    if not text.strip():  # Path("") is the current folder: never what was meant
        raise argparse.ArgumentTypeError("expected a file or folder, got an empty path")
    return text


def _rate(text: str) -> float:
    from .problem import RATE_RANGE

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text[:40]!r}") from None
    low, high = RATE_RANGE
    if not (math.isfinite(value) and low <= value <= high):
        raise argparse.ArgumentTypeError(f"must lie in [{low:g}, {high:g}] Hz, got {text[:40]}")
    return value


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``armopt track: error: argument --rate: ...``), exit code 2."""

    def error(self, message):
        message = message if len(message) <= 200 else message[:197] + "..."
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _cmd_model(args) -> int:
    from .arm import Arm
    from .report import describe_model

    arm = Arm(lengths=tuple(args.lengths), masses=tuple(args.masses), gravity=args.gravity, actuation=args.actuation,
              payload=tuple(args.payload))
    print(describe_model(arm, args.point, args.elbow))
    return EXIT_OK


MAX_JOBS = 256


class _Working:
    """``label... 2.1 s`` on stderr while a step runs, when stderr is a terminal: every
    command that can take more than a second shows that it is alive."""

    def __init__(self, label: str):
        self.label, self.thread, self.stop = label, None, None

    def __enter__(self):
        if sys.stderr.isatty():
            import threading
            import time

            self.stop = threading.Event()
            started = time.perf_counter()

            def tick():
                while not self.stop.wait(0.2):
                    print(f"\r{self.label}... {time.perf_counter() - started:.1f} s", end="", file=sys.stderr, flush=True)

            self.thread = threading.Thread(target=tick, daemon=True)
            self.thread.start()
        return self

    def __exit__(self, *exc):
        if self.thread is not None:
            self.stop.set()
            self.thread.join()
            print("\r\033[K", end="", file=sys.stderr, flush=True)
        return False


REPORT_HELP = "also write report.html: the summary, audit, tracking table and figures in one self-contained page"
JIT_HELP = ("compile the NLP's functions to C with $CC (default gcc) whatever transcription.jit says: also without a cache "
            "folder ($ARMOPT_CACHE_DIR=off: compiled again at every build), and with CasADi's own jit, about 1 s a build, "
            "where CasADi differentiates (via points, goal sequences); the default, auto, compiles once per machine into "
            "$ARMOPT_CACHE_DIR, else $XDG_CACHE_HOME/armopt, else ~/.cache/armopt")


def _load_all(paths) -> tuple[list, int]:
    """Problems from files; an unreadable one is reported and skipped (exit code 2)."""
    from .problem import load_problem

    problems, code = [], EXIT_OK
    names = set()
    for path in paths:
        try:
            problem = load_problem(path)
        except ArmoptError as error:
            print(f"armopt: error: {error}", file=sys.stderr)
            code = EXIT_INPUT
            continue
        name, count = problem.name, 1
        while name in names:  # two files of one name must not share a folder
            count += 1
            name = f"{problem.name}__{count}"
        if name != problem.name:
            print(f"armopt: note: {path}: name {problem.name!r} is taken, writing to {name}/", file=sys.stderr)
            problem = problem.with_changes(name=name)
        names.add(name)
        problems.append(problem)
    return problems, code


def search_options(args) -> dict:
    """``solve``'s search arguments from the command line (None: the problem's own)."""
    return {
        "solver": args.solver,
        "starts": args.starts,
        "mode": "local" if getattr(args, "local", False) else ("global" if getattr(args, "global_search", False) else None),
        "seed": getattr(args, "seed", None),
    }


def _plan_and_write(problem, args):
    from .planner import solve
    from .results import write_plan

    if args.jit:
        problem = problem.with_jit()
    with _Working(f"solving {problem.name}"):
        plan = solve(problem, **search_options(args))
    folder = Path(args.out) / problem.name
    write_plan(plan, folder)
    if args.sample_rate is not None:
        from .results import write_samples

        write_samples(plan, folder, args.sample_rate)
    if not args.no_figures:
        from .plots import plot_plan

        with _Working(f"drawing {problem.name}"):
            plot_plan(plan, folder)
    return plan, folder


def _animate(plan, folder, results=None):
    from .plots import animate

    animate(plan, folder / "animation.gif", results, progress=sys.stderr.isatty())


def _report(folder):
    from .htmlreport import report

    with _Working("writing the report"):
        pages = report(folder)
    more = f" and {len(pages) - 1} problem pages in its folders" if len(pages) > 3 else ""
    print("  report: " + (str(pages[-1]) + more if more else ", ".join(map(str, pages))))


def _passing(problems, code: int, *checks) -> tuple[list, int]:
    """The problems that pass every check (each raises an ArmoptError, one line),
    checked before anything is solved; the others reported, with exit code 2."""
    kept = []
    for problem in problems:
        try:
            for check in checks:
                check(problem)
            kept.append(problem)
        except ArmoptError as error:
            print(f"armopt: error: {error}", file=sys.stderr)
            code = EXIT_INPUT
    return kept, code


def _cmd_solve(args) -> int:
    from .problem import check_sample_size
    from .report import describe_plan

    problems, code = _passing(*_load_all(args.files), lambda problem: check_sample_size(problem, args.sample_rate))
    for problem in problems:
        plan, folder = _plan_and_write(problem, args)
        if args.animate:
            _animate(plan, folder)
        print(describe_plan(plan, folder))
        if args.report:
            _report(folder)
        if not plan.success:
            code = max(code, EXIT_FAILED)
    return code


def _cmd_track(args) -> int:
    from .problem import check_sample_size, check_tracking_size
    from .report import describe_plan, describe_tracking
    from .results import write_json, write_tracking_arrays
    from .tracking import track

    if args.engine in ("mujoco", "both"):
        from .mujoco_engine import INSTALL_HINT, available

        if not available():
            print(f"armopt: error: --engine {args.engine}: mujoco is not installed: {INSTALL_HINT}", file=sys.stderr)
            return EXIT_INPUT
    # too many samples, or a run too long to simulate: refused before anything is solved
    checked, code = _passing(*_load_all(args.files), lambda problem: check_sample_size(problem, args.sample_rate),
                             lambda problem: check_tracking_size(problem, args.rate))
    for problem in checked:
        plan, folder = _plan_and_write(problem, args)
        print(describe_plan(plan, folder))
        if not plan.success:
            code = max(code, EXIT_FAILED)
        if not plan.converged:
            print("  not tracked: the plan did not converge")
            if args.report:
                _report(folder)
            continue
        with _Working(f"tracking {problem.name}"):
            results = track(plan, rate_hz=args.rate, engine=args.engine)
        for r in results:
            for warning in r.warnings:
                print(f"armopt: warning: {problem.name}: {r.label}: {warning}", file=sys.stderr)
            if not r.passed:
                code = max(code, EXIT_FAILED)
        write_json(folder / "tracking.json", [r.to_dict() for r in results])
        write_tracking_arrays(results, folder)
        if not args.no_figures:
            from .plots import plot_tracking

            with _Working(f"drawing {problem.name}'s tracking"):
                plot_tracking(plan, results, folder)
        if args.animate:
            _animate(plan, folder, results)
        print(describe_tracking(results))
        if args.report:
            _report(folder)
    return code


def _cmd_export(args) -> int:
    from .mjcf import export

    problems, code = _load_all([args.file])
    for problem in problems:
        print(f"wrote {export(problem, args.mjcf)}")
    return code


def _cmd_bench(args) -> int:
    from .bench import run, run_batch_bench

    if args.global_search:
        from .globalbench import run_global

        table, _ = run_global(Path(args.set), Path(args.out), seeds=args.seeds)
        print(table)
        print(f"wrote {args.out}/global_bench.md")
        return EXIT_OK
    if args.batch:
        with _Working("measuring batch throughput"):
            text = run_batch_bench(Path(args.out))
        print(text)
        print(f"wrote {args.out}/batch_bench.md")
        return EXIT_OK
    with _Working("measuring accuracy and speed" + (" (--quick: about a minute)" if args.quick else "")):
        text = run(Path(args.out), quick=args.quick)
    print(text)
    print(f"wrote {args.out}/bench.md and {args.out}/convergence.png")
    return EXIT_OK


def _cmd_batch(args) -> int:
    from .batch import Options, run_batch
    from .plots import plot_batch

    search = search_options(args)
    options = Options(
        solver=args.solver, starts=args.starts, mode=search["mode"], seed=search["seed"], track=args.track, warm_start=args.warm_start,
        jit=args.jit, time_limit_s=args.time_limit,
    )
    figures = False if args.no_figures else (True if args.figures else None)
    result = run_batch(
        args.paths, args.out, args.jobs, options, progress=not args.no_progress and sys.stderr.isatty(),  # no bar in a log or a pipe
        scheduler=args.scheduler, dask=args.dask, figures=figures, max_problems=args.max_problems,
    )
    c = result.counts
    rate = (c["solved"] + c["failed"] - c["reused"]) / result.wall_time_s if result.wall_time_s else 0.0
    print(
        f"batch: {c['total']} problems: {c['solved']} solved, {c['failed']} failed, {c['input_error']} input errors, "
        f"{c['reused']} reused from an earlier run; {result.wall_time_s:.1f} s ({rate:.1f} problems/s)"
        + (" - interrupted" if result.interrupted else "")
    )
    if c.get("unreachable"):
        print(f"batch: {c['unreachable']} goals unreachable, skipped (outside the arm's reach; status 'unreachable' in batch.csv)")
    if result.interrupted:  # the command is ending: a second Ctrl-C must not turn into a traceback
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    views = [] if result.interrupted else plot_batch(args.out)
    print(f"wrote {args.out}/batch.csv, {args.out}/batch.json" + "".join(f", {v}" for v in views))
    if args.report and not result.interrupted:
        _report(args.out)
    if result.interrupted:
        return EXIT_INTERRUPTED.get(result.signal, 130)
    failing = [row["name"] for row in result.rows if str(row.get("track_failed") or 0) not in ("0", "")]
    if failing:
        print(f"armopt: warning: a tracked controller failed on {len(failing)} problems: {', '.join(failing[:5])}", file=sys.stderr)
        return max(result.exit_code, EXIT_FAILED)
    return result.exit_code


def _cmd_plot(args) -> int:
    folder = Path(args.folder)
    if (folder / "batch.csv").is_file():
        from .plots import plot_batch

        views = plot_batch(folder)
        if not views:
            print(f"armopt: nothing to draw in {folder}/batch.csv (no goal grid, no duration sweep)", file=sys.stderr)
            return EXIT_INPUT
    elif (folder / "summary.json").is_file():
        from .plots import plot_plan, plot_tracking
        from .results import read_plan, read_tracking

        plan = read_plan(folder)
        views = plot_plan(plan, folder)
        results = read_tracking(folder)
        if results:
            views += plot_tracking(plan, results, folder)
    else:
        print(f"armopt: error: {folder}: neither a batch folder (batch.csv) nor a plan folder (summary.json)", file=sys.stderr)
        return EXIT_INPUT
    print("wrote " + ", ".join(map(str, views)))
    return EXIT_OK


def _cmd_report(args) -> int:
    from .htmlreport import report

    try:
        with _Working("writing the report"):
            pages = report(args.folder)
    except FileNotFoundError as error:
        print(f"armopt: error: {error}", file=sys.stderr)
        return EXIT_INPUT
    shown = pages if len(pages) <= 3 else [pages[-1], f"{len(pages) - 1} more pages in {args.folder}'s folders"]
    print("wrote " + ", ".join(map(str, shown)))
    return EXIT_OK


def _cmd_check(args) -> int:
    from .batch import problem_files
    from .plots import is_unreachable
    from .sweep import load_points

    code = EXIT_OK
    paths = []
    for path in args.files:
        if Path(path).is_dir():  # a folder of problems, as batch reads it
            files, errors = problem_files(Path(path))
            for point in errors:
                print(f"armopt: error: {point.error}", file=sys.stderr)
                code = EXIT_INPUT
            if not files and not errors:
                print(f"armopt: error: {path}: no .yaml or .yml files in this folder", file=sys.stderr)
                code = EXIT_INPUT
            paths += files
        else:
            paths.append(path)
    for path in paths:
        points = load_points(path)
        bad = [p for p in points if p.problem is None]
        skipped = [p for p in bad if len(points) > 1 and is_unreachable({"error": p.error})]
        said = set()
        for point in bad:
            if point not in skipped:
                if point.error not in said:  # a sweep's points share a bad grid key's message: said once
                    print(f"armopt: error: {point.error}", file=sys.stderr)
                    said.add(point.error)
                code = EXIT_INPUT
        if len(bad) == len(skipped):
            if len(points) == 1:
                problem = points[0].problem
                kind = "free" if problem.duration.free else f"{problem.duration.value:g} s"
                print(f"{path}: ok ({problem.name}: duration {kind}, {problem.transcription.method} "
                      f"N = {problem.transcription.intervals})")
            else:
                print(f"{path}: ok (a sweep of {len(points)} problems"
                      + (f"; {len(skipped)} goals unreachable, would be skipped" if skipped else "") + ")")
    return code


def _cmd_init(args) -> int:
    from .schema import template

    path = Path(args.name if args.name.endswith((".yaml", ".yml")) else f"{args.name}.yaml")
    name = path.stem
    if not name or name.startswith("."):  # '' would write the hidden file .yaml
        print(f"armopt: error: init: {args.name!r} is not a name for a problem (e.g. my_reach)", file=sys.stderr)
        return EXIT_INPUT
    if path.exists():
        print(f"armopt: error: {path}: already exists; not overwritten", file=sys.stderr)
        return EXIT_INPUT
    path.write_text(template(name, str(path)))
    print(f"wrote {path}: check it with `armopt check {path}`, solve it with `armopt solve {path} --out out --report`")
    return EXIT_OK


def _add_search_options(parser, batch: bool = False):
    parser.add_argument(
        "--starts", type=_whole(1, MAX_STARTS), metavar="K",
        help="starts the search runs (exactly K; default: its own count, see docs/search.md; a K at least the "
        "count a default search reports runs the default's starts first, then more); "
        "with --local, the guesses to try, in turn: the base class, one turn of both joints the other way, "
        "other durations of a free window, obstacle bumps (default 1; 6 with a free duration or obstacles)",
    )
    parser.add_argument("--seed", type=_whole(0, MAX_SEED), metavar="S", help="seed of the search's random starts (default: search.seed, else 0)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument(
        "--local", action="store_true",
        help="a local solve instead of the global search: one guess in the base class; with a free duration or obstacles "
        "6 (durations of the window, one turn of both joints the other way, obstacle bumps); more with --starts (as search.mode: local)",
    )
    mode.add_argument(
        "--global", dest="global_search", action="store_true",
        help="the global search even where the file says search.mode: local" + (" (batch: every problem)" if batch else "")
        + "; problems with via points or goals are solved locally all the same (docs/phases.md)",
    )


def _add_plan_options(parser):
    parser.add_argument("files", nargs="+", type=_path, metavar="FILE", help="problem files (YAML)")
    parser.add_argument("--out", type=_folder, default="results", metavar="DIR", help="output folder (default: results)")
    parser.add_argument(
        "--solver", choices=["auto", "ipopt", "fatrop"],
        help="NLP solver of the plan (default: the problem's, else auto: fatrop for a local multi-start of a fixed duration up to N = 100, else ipopt; the global search screens its starts on fatrop, on ipopt with obstacles)",
    )
    _add_search_options(parser)
    parser.add_argument("--jit", action="store_true", help=JIT_HELP)
    parser.add_argument("--no-figures", action="store_true", help="write no figures")
    parser.add_argument("--animate", action="store_true", help="also write animation.gif of the arm following the plan")
    parser.add_argument("--report", action="store_true", help=REPORT_HELP)
    parser.add_argument(
        "--sample-rate", type=_positive(RATE_RANGE[1], " Hz"), metavar="HZ",
        help=f"also write sampled.csv and sampled.npz: the plan at HZ (> 0, at most {RATE_RANGE[1]:g}) from the scheme's own interpolant",
    )



def build_parser() -> argparse.ArgumentParser:
    from .batch import TIME_LIMIT_S
    from .problem import LENGTH_RANGE, MASS_RANGE, MAX_GRAVITY
    from .sweep import MAX_POINTS

    parser = _Parser(
        prog="armopt",
        description="Plan minimum-torque motions for planar two-link arms and check that they can be followed.",
    )
    parser.add_argument("--version", action="version", version=f"armopt {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    model = commands.add_parser("model", help="print kinematics, statics and dynamics of an arm at a point")
    model.add_argument("--lengths", type=_within(*LENGTH_RANGE, " m"), nargs=2, default=[1.0, 1.0], metavar=("L1", "L2"), help="link lengths [m] (default 1 1)")
    model.add_argument("--masses", type=_within(*MASS_RANGE, " kg"), nargs=2, default=[1.0, 1.0], metavar=("M1", "M2"), help="link masses [kg] (default 1 1)")
    model.add_argument("--gravity", type=_within(0.0, MAX_GRAVITY, " m/s^2"), default=9.81, help="[m/s^2] along -y (default 9.81)")
    model.add_argument("--actuation", choices=["absolute", "relative"], default="absolute", help="where the motors sit: absolute (both at the base) or relative (shoulder and elbow motors); default absolute")
    model.add_argument("--payload", type=_within(0.0, MASS_RANGE[1]), nargs=2, default=[0.0, 0.0], metavar=("MASS", "INERTIA"),
                       help="a load at the tip: [kg], [kg m^2 about its centre] (default none)")
    model.add_argument("--point", type=_within(-1e4, 1e4, " m"), nargs=2, default=[1.2, -0.6], metavar=("X", "Y"), help="the end-effector point [m] (default 1.2 -0.6)")
    model.add_argument("--elbow", choices=["positive", "negative"], default="positive", help="IK branch: the sign of sin(q2 - q1), the elbow angle (default positive)")
    model.set_defaults(func=_cmd_model)

    solve = commands.add_parser("solve", help="plan each problem and write summary.json, trajectory.csv, figures")
    _add_plan_options(solve)
    solve.set_defaults(func=_cmd_solve)

    track = commands.add_parser(
        "track", help="plan, then replay the plan under each controller in closed loop; writes tracking.json"
    )
    _add_plan_options(track)
    track.add_argument("--rate", type=_rate, metavar="HZ", help="control rate [Hz] (default: tracking.rate_hz, else 1000)")
    track.add_argument(
        "--engine", choices=["builtin", "mujoco", "both"],
        help="simulator that steps the plant (default: tracking.engine, else builtin); both: each controller under each, side by side",
    )
    track.set_defaults(func=_cmd_track)

    export = commands.add_parser("export", help="write the problem's arm and obstacles as a MuJoCo model (MJCF)")
    export.add_argument("file", type=_path, metavar="FILE", help="a problem file (YAML)")
    export.add_argument("--mjcf", type=_path, required=True, metavar="PATH", help="the MJCF file to write")
    export.set_defaults(func=_cmd_export)

    batch = commands.add_parser(
        "batch", help="plan many problems in parallel: files, folders and sweep files; writes batch.csv"
    )
    batch.add_argument("paths", nargs="+", type=_path, metavar="PATH", help="problem files, folders of them, sweep files")
    batch.add_argument("--out", type=_folder, default="results", metavar="DIR", help="output folder (default: results)")
    batch.add_argument("-j", "--jobs", type=_whole(1, MAX_JOBS), metavar="N", help="worker processes (default: the number of cores)")
    batch.add_argument(
        "--solver", choices=["auto", "ipopt", "fatrop"],
        help="NLP solver (default: each problem's, else auto: fatrop for a fixed duration up to N = 100, as a batch solves each structure many times, else ipopt)",
    )
    _add_search_options(batch, batch=True)
    batch.add_argument(
        "--time-limit", type=_positive(86400.0, " s"), default=TIME_LIMIT_S, metavar="SECONDS",
        help=f"wall time one problem may take before its worker is stopped and a time-limit row recorded (default {TIME_LIMIT_S:g})",
    )
    batch.add_argument(
        "--max-problems", type=_whole(1, 10_000_000), default=MAX_POINTS, metavar="N",
        help=f"refuse a batch of more problems than this (default {MAX_POINTS:,})",
    )
    batch.add_argument("--jit", action="store_true", help=JIT_HELP)
    batch.add_argument("--track", action="store_true", help="also replay each plan under the controllers")
    batch.add_argument("--warm-start", action="store_true", help="start each problem from the previous solution of its worker")
    figures = batch.add_mutually_exclusive_group()
    figures.add_argument("--figures", action="store_true", help="write each problem's figures (default: only up to 20 problems)")
    figures.add_argument("--no-figures", action="store_true", help="write no per-problem figures")
    batch.add_argument("--dask", action="store_true", help="run on a local Dask cluster (needs armopt[dask])")
    batch.add_argument("--scheduler", metavar="ADDRESS", help="run on an existing Dask scheduler, e.g. tcp://host:8786")
    batch.add_argument("--no-progress", action="store_true", help="no progress bar (there is none when stderr is not a terminal)")
    batch.add_argument("--report", action="store_true", help="also write report.html: a sortable table and the maps")
    batch.set_defaults(func=_cmd_batch)

    plot = commands.add_parser("plot", help="redraw a plan folder's figures (joints, workspace, tracking; "
                               "alternatives.png needs the search's optima, drawn by solve only), or a batch folder's maps")
    plot.add_argument("folder", metavar="DIR", help="a plan folder (summary.json, plan.npz) or a batch folder (batch.csv)")
    plot.set_defaults(func=_cmd_plot)

    report = commands.add_parser("report", help="write a self-contained HTML page per problem and per batch")
    report.add_argument("folder", metavar="DIR", help="a plan folder, a batch folder, or a folder of plan folders")
    report.set_defaults(func=_cmd_report)

    check = commands.add_parser("check", help="validate problem and sweep files without solving (exit 2 on an error)")
    check.add_argument("files", nargs="+", metavar="PATH", help="problem or sweep files (YAML), or folders of them (as batch reads them)")
    check.set_defaults(func=_cmd_check)

    init = commands.add_parser("init", help="write NAME.yaml: a commented template problem file")
    init.add_argument("name", metavar="NAME", help="the problem's name (or a path ending in .yaml)")
    init.set_defaults(func=_cmd_init)

    bench = commands.add_parser("bench", help="measure accuracy and speed of the planner on this machine")
    bench.add_argument("--out", default="results/bench", metavar="DIR", help="where to write bench.md (default: results/bench)")
    bench.add_argument("--quick", action="store_true", help="fewer meshes and repeats")
    bench.add_argument("--batch", action="store_true", help="measure batch throughput instead (400 goals, 1 and 2 workers)")
    bench.add_argument(
        "--global", dest="global_search", action="store_true",
        help="measure the default global search against the best known plan (the brute-force best, or cheaper) of each problem of --set instead",
    )
    bench.add_argument("--set", default="bench/global", metavar="DIR", help="the --global problem set and its reference.json (default: bench/global)")
    bench.add_argument(
        "--seeds", type=_seed_list, default=None, metavar="S,S,...",
        help="--global: run each search once per seed (default: once, at each problem's own search.seed, else 0); the table says how the other seeds did",
    )
    bench.set_defaults(func=_cmd_bench)
    return parser


class _Terminated(KeyboardInterrupt):
    """SIGTERM stops a command as Ctrl-C does (a batch handles both itself)."""


def _terminate(number, frame):
    raise _Terminated


def _one_line(message, category, filename, lineno, line=None) -> str:
    """A warning as the command line says everything: one line, no source quoted."""
    return f"armopt: warning: {message}\n"


def main(argv=None) -> int:
    for stream in (sys.stdout, sys.stderr):  # a file name that is not UTF-8 must not crash a print
        try:
            stream.reconfigure(errors="backslashreplace")
        except (AttributeError, ValueError):
            pass
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit:
        return exit.code if isinstance(exit.code, int) else EXIT_INPUT
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return EXIT_INPUT
    signal.signal(signal.SIGTERM, _terminate)
    warnings.formatwarning = _one_line
    try:
        return args.func(args)
    except (ArmoptError, ValueError) as error:
        print(f"armopt: error: {error}", file=sys.stderr)
        return EXIT_INPUT
    except OSError as error:  # e.g. an --out folder that cannot be written, a full disk
        where = error.filename or getattr(args, "out", None) or getattr(args, "folder", None) or "armopt"
        flag = ""  # the option that named a path that cannot be one (not a full disk)
        wrong_path = error.errno in (errno.ENOENT, errno.ENOTDIR, errno.EISDIR, errno.EEXIST, errno.EACCES, errno.EROFS, errno.EPERM)
        for name, option in (("out", "--out"), ("mjcf", "--mjcf")) if wrong_path else ():
            given = getattr(args, name, None)
            if given is not None and (Path(where) == Path(given) or Path(given) in Path(where).parents):
                flag = f"{option} "
                break
        print(f"armopt: error: {flag}{display_path(where)}: {error.strerror or error.__class__.__name__}", file=sys.stderr)
        return EXIT_INPUT
    except MemoryError:
        print("armopt: error: out of memory", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt as interrupt:
        print("armopt: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED[signal.SIGTERM] if isinstance(interrupt, _Terminated) else 130


if __name__ == "__main__":
    sys.exit(main())
