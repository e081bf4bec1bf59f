"""Brute-force reference for the global-search benchmark (issue 10).

For every problem in bench/global/*.yaml: many seeded random LOCAL solves through
the public API, each from a random winding class (a, b), a random joint-space bump
and (free duration) a random duration log-uniform over the window. The best
converged cost is the reference the global search is measured against.

This script does not use any global search: each start is one
``solve(shifted, guess=Guess(...), solver="ipopt", workers=1)``, where ``shifted`` is
the problem with its goal angles moved by whole turns per joint,
``goal.q + 2 pi (a, b)``, given as ``q`` (so nothing re-chooses the winding).

Run from the repository root:

    python bench/global/brute_force.py                 # all problems, 300 starts each
    python bench/global/brute_force.py --only swingup_weak_fixed --starts 50 --out /tmp/x.json

Writes bench/global/reference.json (the summary per problem) and
bench/global/starts/<name>.csv (every start). One process, one worker.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import multiprocessing
import platform
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np

import armopt
from armopt import load_problem, solve
from armopt.searchspace import Guess

HERE = Path(__file__).resolve().parent
TWO_PI = 2 * math.pi
SUCCESS = ("optimal", "acceptable")
TURNS = range(-2, 3)  # a, b in -2..2
MAX_BUMP = 4.0  # [rad], magnitude of the random bump pair
DISTINCT_RTOL = 1e-6
TOP = 10


def git(*args) -> str:
    try:
        return subprocess.run(["git", *args], cwd=HERE, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def allowed_classes(problem) -> list[tuple[int, int]]:
    """Winding classes (a, b) whose goal elbow angle q2 - q1 lies in limits.elbow."""
    q1, q2 = problem.goal.q
    classes = []
    for a in TURNS:
        for b in TURNS:
            if problem.limits.elbow is not None:
                low, high = problem.limits.elbow
                theta = (q2 + TWO_PI * b) - (q1 + TWO_PI * a)
                if not low <= theta <= high:
                    continue
            classes.append((a, b))
    return classes


def shifted(problem, a: int, b: int):
    q = (problem.goal.q[0] + TWO_PI * a, problem.goal.q[1] + TWO_PI * b)
    return problem.with_changes(goal=dataclasses.replace(problem.goal, q=q, xy=None))


def class_of(problem, plan) -> tuple[int, int]:
    """The winding class a plan ends in, from its final angles (works for any plan)."""
    turns = (np.asarray(plan.q[-1]) - np.asarray(problem.goal.q)) / TWO_PI
    return int(np.round(turns[0])), int(np.round(turns[1]))


def excursion(plan) -> list[float]:
    """Per joint, how far [rad] the path leaves the interval between its start and end
    angles: > 0 means a back-swing or an over-swing."""
    q = np.asarray(plan.trajectory.state(plan.trajectory.sample(10))[:, :2])
    out = []
    for j in range(2):
        lo, hi = sorted((q[0, j], q[-1, j]))
        out.append(float(max(lo - q[:, j].min(), q[:, j].max() - hi, 0.0)))
    return out


def backswing(plan) -> list[float]:
    """Per joint, how far [rad] the path first moves against its net direction."""
    q = np.asarray(plan.trajectory.state(plan.trajectory.sample(10))[:, :2])
    out = []
    for j in range(2):
        net = q[-1, j] - q[0, j]
        against = (q[:, j] - q[0, j]) * (-np.sign(net) if net != 0 else 1.0)
        out.append(float(max(against.max(), 0.0)))
    return out


def audit_of(plan) -> dict:
    a = plan.audit
    if a is None:
        return {"max_defect": None, "replay_error": None, "max_violation": None}
    return {"max_defect": a.max_defect, "replay_error": a.replay_error, "max_violation": a.max_violation}


_PROBLEM = None  # the problem of the starts, set before the workers fork


def _one_start(draw):
    """One random local solve: (the start's row, a summary of its plan's shape).
    ``refine``: refined to the tolerance (the planner's default) and judged by
    its audit; else on the file's mesh, judged by the solver alone."""
    i, a, b, T0, bump, refine = draw
    problem = _PROBLEM
    if not refine:
        problem = problem.with_changes(transcription=dataclasses.replace(problem.transcription, refine=False))
    label = f"start {i}: class ({a:+d},{b:+d}), T0={T0:.3f}, bump=({bump[0]:+.2f},{bump[1]:+.2f})"
    t = time.perf_counter()
    plan = solve(shifted(problem, a, b), guess=Guess(label, T0, 0, bump), solver="ipopt", workers=1)
    wall = time.perf_counter() - t
    ok = (plan.status in SUCCESS if refine else plan.converged) and math.isfinite(plan.cost)
    row = {
        "start": i,
        "a": a,
        "b": b,
        "guess_duration": T0,
        "bump1": bump[0],
        "bump2": bump[1],
        "status": plan.status,
        "converged": ok,
        "cost": plan.cost if math.isfinite(plan.cost) else None,
        "duration": plan.duration,
        "intervals": plan.intervals,
        "local_error": plan.audit.local_error if plan.audit is not None else None,
        "iterations": plan.iterations,
        "solve_time_s": plan.solve_time_s,
        "wall_s": wall,
        **audit_of(plan),
    }
    summary = {"audit": audit_of(plan), "excursion": excursion(plan), "backswing": backswing(plan)}
    return row, summary


def run_problem(path: Path, starts: int, seed: int, log, workers: int = 1, refine_top: int = 40) -> tuple[dict, list[dict]]:
    problem = load_problem(path)
    rng = np.random.default_rng([seed, zlib.crc32(problem.name.encode())])
    classes = allowed_classes(problem)
    free = problem.duration.free
    d = problem.duration

    # Today's default, for the gap.
    t0 = time.perf_counter()
    default = solve(problem, workers=1)
    default_wall = time.perf_counter() - t0
    default_record = {
        "cost": default.cost if default.success else None,
        "status": default.status,
        "class": list(class_of(problem, default)),
        "duration": default.duration,
        "starts": len(default.starts),
        "wall_s": default_wall,
        "audit": audit_of(default),
    }

    # Every start's random draws first, in the order of the serial version, so
    # the starts are the same whatever the number of workers.
    draws = []
    for i in range(starts):
        a, b = classes[rng.integers(len(classes))]
        angle = rng.uniform(0, TWO_PI)
        magnitude = rng.uniform(0, MAX_BUMP)
        bump = (float(magnitude * math.cos(angle)), float(magnitude * math.sin(angle)))
        T0 = float(math.exp(rng.uniform(math.log(d.min), math.log(d.max)))) if free else float(d.value)
        draws.append((i, int(a), int(b), T0, bump))

    rows: list[dict] = []
    best_plan, best_row = None, None
    wall0 = time.perf_counter()
    global _PROBLEM
    _PROBLEM = problem

    def run(items):
        if workers > 1:
            with multiprocessing.get_context("fork").Pool(workers) as pool:
                return pool.map(_one_start, items, chunksize=1)
        return [_one_start(item) for item in items]

    # Stage 1: every start on the file's mesh. Stage 2: the best REFINE_TOP
    # distinct optima of stage 1 solved again from their starts and refined to
    # the tolerance, as the planner returns plans; the best accurate one wins.
    screened = run([(*draw, False) for draw in draws])
    ranked, seen = [], []
    for row, _ in sorted((r for r in screened if r[0]["converged"]), key=lambda r: r[0]["cost"]):
        key = (row["a"], row["b"], round(row["cost"], 6))
        if key not in seen:
            seen.append(key)
            ranked.append(row)
    top = ranked[:refine_top]
    refined = {row["start"]: result for row, result in zip(top, run([(row["start"], row["a"], row["b"], row["guess_duration"], (row["bump1"], row["bump2"]), True) for row in top]))}
    for row, _ in screened:
        accurate = refined.get(row["start"])
        out = {**row, "cost_on_mesh": row["cost"], "intervals_on_mesh": row["intervals"], "status_on_mesh": row["status"]}
        if accurate is None:
            out.update(refined_here=False, converged=False, cost=None, status="not refined")
        else:
            arow, summary = accurate
            out.update(arow, refined_here=True, cost_on_mesh=row["cost"], intervals_on_mesh=row["intervals"], status_on_mesh=row["status"])
            if out["converged"] and (best_row is None or out["cost"] < best_row["cost"]):
                best_plan, best_row = summary, out
        rows.append(out)
    brute_wall = time.perf_counter() - wall0

    converged = [r for r in rows if r["converged"]]
    optima: list[dict] = []
    for r in sorted(converged, key=lambda r: r["cost"]):
        same = next(
            (o for o in optima if (o["class"] == [r["a"], r["b"]]) and abs(r["cost"] - o["cost"]) <= DISTINCT_RTOL * max(1.0, abs(o["cost"]))),
            None,
        )
        if same is not None:
            same["hits"] += 1
            continue
        optima.append(
            {
                "cost": r["cost"],
                "class": [r["a"], r["b"]],
                "duration": r["duration"],
                "found_by": r["start"],
                "guess_duration": r["guess_duration"],
                "bump": [r["bump1"], r["bump2"]],
                "hits": 1,
                "max_defect": r["max_defect"],
                "replay_error": r["replay_error"],
                "max_violation": r["max_violation"],
            }
        )
    best_cost = best_row["cost"] if best_row else None
    gap = None
    if best_cost is not None and default_record["cost"] is not None:
        gap = (default_record["cost"] - best_cost) / abs(best_cost)
    record = {
        "name": problem.name,
        "file": str(path.relative_to(HERE.parent.parent)) if path.is_relative_to(HERE.parent.parent) else str(path),
        "intervals": problem.transcription.intervals,
        "method": problem.transcription.method,
        "free_duration": free,
        "classes_allowed": [list(c) for c in classes],
        "seed": seed,
        "starts": starts,
        "converged": len(converged),  # of the refined ones: accurate plans
        "converged_on_mesh": sum(1 for r, _ in screened if r["converged"]),
        "refined": len(top),
        "distinct_optima": len(optima),
        "best_cost": best_cost,
        "best_class": [best_row["a"], best_row["b"]] if best_row else None,
        "best_duration": best_row["duration"] if best_row else None,
        "best_start": best_row["start"] if best_row else None,
        "best_hits": optima[0]["hits"] if optima else 0,
        "best_audit": best_plan["audit"] if best_plan else None,
        "best_excursion": best_plan["excursion"] if best_plan else None,
        "best_backswing": best_plan["backswing"] if best_plan else None,
        "best_intervals": best_row["intervals"] if best_row else None,
        "top_optima": optima[:TOP],
        "default": default_record,
        "default_gap": gap,
        "brute_force_wall_s": brute_wall,
        "mean_start_wall_s": brute_wall / starts,
    }
    finalize(record)
    log(
        f"{problem.name:26s} best {best_cost:10.4f} class {record['best_class']} T={record['best_duration']:.3f} "
        f"| default {default_record['cost']} gap {gap if gap is None else f'{gap:.2%}'} "
        f"| {len(converged)}/{starts} conv, {len(optima)} optima, {brute_wall:.0f} s"
    )
    return record, rows


#: the sources of a best known cost that a run of this script computes; any other
#: is a plan found since (recorded by hand, with its run) and is kept while lower
OWN_SOURCES = ("brute-force", "default")


def finalize(record: dict, earlier: dict | None = None) -> dict:
    """Derived fields: the best known cost, the smallest of the brute force's best,
    today's default (the default's few guesses sometimes find what random starts miss)
    and a cheaper plan found since (``earlier``'s, else the record's own, when its
    source is neither), and the default's gap to it. Needs no solve: ``--finalize``
    reapplies it to a file."""
    best, default = record["best_cost"], record["default"]["cost"]
    candidates = [(c, s) for c, s in ((best, "brute-force"), (default, "default")) if c is not None]
    found = earlier if earlier is not None else record
    if found.get("best_known_cost") is not None and found.get("best_known_source") not in OWN_SOURCES:
        candidates.append((found["best_known_cost"], found["best_known_source"]))
    cost, source = min(candidates) if candidates else (None, None)
    record["best_known_cost"], record["best_known_source"] = cost, source
    record["default_gap_to_best_known"] = None if default is None or cost is None else (default - cost) / abs(cost)
    record["brute_force_gap_to_default"] = None if default is None or best is None else (best - default) / abs(default)
    return record


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=300)
    parser.add_argument("--seed", type=int, default=10)
    parser.add_argument("--only", nargs="*", help="problem names (file stems) to run")
    parser.add_argument("--out", default=str(HERE / "reference.json"))
    parser.add_argument("--starts-dir", default=str(HERE / "starts"))
    parser.add_argument("--refine-top", type=int, default=40, help="distinct optima of the first stage refined to the tolerance (default 40)")
    parser.add_argument("--workers", type=int, default=1, help="processes for the starts (the same starts and results for any number)")
    parser.add_argument("--finalize", action="store_true", help="only recompute the derived fields of --out, no solves")
    args = parser.parse_args(argv)
    if args.finalize:
        out = Path(args.out)
        reference = json.loads(out.read_text())
        for record in reference["problems"].values():
            finalize(record)
        out.write_text(json.dumps(reference, indent=1) + "\n")
        return

    files = sorted(HERE.glob("*.yaml"))
    if args.only:
        files = [f for f in files if f.stem in args.only]
    # The example first.
    files.sort(key=lambda f: f.stem != "free_duration_example")
    out, starts_dir = Path(args.out), Path(args.starts_dir)
    starts_dir.mkdir(parents=True, exist_ok=True)
    # Plans found since the last run (best_known_source not this script's) are kept.
    earlier = json.loads(out.read_text())["problems"] if out.exists() else {}
    reference = {
        "armopt_commit": git("rev-parse", "HEAD"),
        "armopt_src_clean": git("status", "--porcelain", "--", "src") == "",
        "armopt_version": armopt.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "starts_per_problem": args.starts,
        "seed": args.seed,
        "turns_per_joint": [min(TURNS), max(TURNS)],
        "max_bump_rad": MAX_BUMP,
        "distinct_rtol": DISTINCT_RTOL,
        "command": "python bench/global/brute_force.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "problems": {},
    }
    total0 = time.perf_counter()
    for path in files:
        record, rows = run_problem(path, args.starts, args.seed, lambda s: print(s, flush=True), args.workers, args.refine_top)
        if record["name"] in earlier:
            finalize(record, earlier[record["name"]])
        reference["problems"][record["name"]] = record
        with open(starts_dir / f"{record['name']}.csv", "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            for row in rows:
                writer.writerow({k: (f"{v:.10g}" if isinstance(v, float) else v) for k, v in row.items()})
        reference["total_wall_s"] = time.perf_counter() - total0
        out.write_text(json.dumps(reference, indent=1) + "\n")  # after each problem: partial results survive
    print(f"total {time.perf_counter() - total0:.0f} s -> {out}")


if __name__ == "__main__":
    main()
