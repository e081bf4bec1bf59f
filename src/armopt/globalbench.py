"""``armopt bench --global``: the default search against the best known plan.

The set lives in ``bench/global/``: multi-modal problems (``*.yaml``) and
``reference.json``, the best optimum that at least 300 seeded random local
starts found for each, computed once by ``bench/global/brute_force.py``
(see its README). For each problem this measures, in one run:

- the default ``armopt.solve`` (the global search): its cost, the relative gap
  to the best known (``best_known_cost``: the brute-force best, or a cheaper
  accurate plan that a later default found), the starts it ran and its wall time;
- one local solve of the same problem (``search: {mode: local}`` with one
  start) for the ratio of the two wall times. Both start with an empty NLP
  cache, so both include their construction;
- the careful bare CasADi + IPOPT script of the basic reach
  (:data:`armopt.bench.CAREFUL_SCRIPT`), timed before the first problem and
  after the last: each search's wall time in that script's solves is a
  figure another machine can compare (this machine's timings drift 1.5 to 2x
  from hour to hour, and machines differ more). The issue's bound, 3 s on a
  machine where that script solves in 7 ms, is :data:`BOUND_BARE` of them.

A search is counted against two references: the best known (the table's gap)
and the brute-force best alone (``best_cost``, the issue's reference).

With ``seeds`` (``--seeds 0,1,2``) each problem's search runs once per seed:
the table's row is the first seed's, and a column and the summary say how the
others did. One seed's hit can be luck (the random starts and the hops differ
from seed to seed); the share over several seeds is the search's hit rate.
"""

from __future__ import annotations

import json
import math
import statistics
import time
from pathlib import Path

from . import nlp
from .planner import solve
from .problem import load_problem

#: A search reaches the best known when its cost is within this (relative).
HIT = 1e-3
#: The issue's time bound [s] for one search, on the machine where the careful
#: bare script solved the basic reach in :data:`BRIEF_BARE_S` (the brief's figures).
BOUND_S = 3.0
BRIEF_BARE_S = 0.007
#: ... that bound in the careful script's solves, the same on any machine
BOUND_BARE = BOUND_S / BRIEF_BARE_S
#: ... and the issue's other bound: at most this many times one local solve of the problem
BOUND_LOCAL = 30.0


def bare_solve_s(repeats: int = 15) -> float:
    """The careful bare script's solve of the basic reach here [s]: the median of ``repeats``."""
    from .bench import careful_script

    _, times, _, _ = careful_script(50, repeats)
    return float(statistics.median(times))


def run_global(folder: Path = Path("bench/global"), out: Path | None = None, names: list[str] | None = None, progress=print,
               seeds: tuple[int, ...] | None = None, calibrate: bool = True) -> tuple[str, list[dict]]:
    """Measure every problem of ``folder`` (or those in ``names``), the search
    once per seed of ``seeds`` (None: once, at the problem's own
    ``search.seed``); returns the markdown table and the rows (the first
    seed's, each with ``runs``: every seed's). Writes ``out/global_bench.md``
    if ``out``. ``calibrate``: time the careful bare script before and after
    (each row's ``bare_solves``: its wall time in that script's solves, the
    mean of the two medians, ``bare["unit_s"]``)."""
    folder = Path(folder)
    seeds = (None,) if not seeds else tuple(int(s) for s in seeds)
    reference = json.loads((folder / "reference.json").read_text())["problems"]
    bare = {"before_s": bare_solve_s()} if calibrate else None
    rows = []
    for path in sorted(folder.glob("*.yaml")):
        name = path.stem
        if name not in reference or (names and name not in names):
            continue
        problem = load_problem(path)
        best = float(reference[name].get("best_known_cost", reference[name]["best_cost"]))
        brute = float(reference[name]["best_cost"])
        nlp.build.cache_clear()
        started = time.perf_counter()
        local = solve(problem, mode="local", starts=1)
        local_wall = time.perf_counter() - started
        runs = []
        for seed in seeds:
            nlp.build.cache_clear()
            started = time.perf_counter()
            plan = solve(problem, seed=seed)
            wall = time.perf_counter() - started
            gap = _gap(plan.cost, best)
            # A plan that is not a success (inaccurate, violating a limit) reaches nothing, whatever its cost.
            runs.append({"seed": plan.search.seed if seed is None else seed, "plan": plan, "cost": plan.cost, "gap": gap,
                         "hit": plan.success and gap <= HIT, "brute_force_hit": plan.success and _gap(plan.cost, brute) <= HIT,
                         "wall_s": wall, "ratio": wall / local_wall})
        plan, gap, wall, hit = runs[0]["plan"], runs[0]["gap"], runs[0]["wall_s"], runs[0]["hit"]
        report = plan.search
        row = {
            "name": name,
            "best": best,
            "brute_force": brute,
            "cost": plan.cost,
            "gap": gap,
            "hit": hit,
            "status": plan.status,
            "starts": report.starts_run,
            "converged": report.converged,
            "distinct": report.distinct,
            "searched": report.reason is not None and report.mode == "global" and bool(report.optima),
            "wall_s": wall,
            "local_cost": local.cost,
            "local_status": local.status,
            "local_success": local.success,
            "local_wall_s": local_wall,
            "ratio": wall / local_wall,
            "runs": [{k: v for k, v in run.items() if k != "plan"} for run in runs],
        }
        rows.append(row)
        if progress:
            others = "".join(f"; seed {r['seed']}: {r['cost']:.4f} ({r['gap']:+.2e}), {r['wall_s']:.2f} s" for r in row["runs"][1:])
            progress(f"{name}: cost {plan.cost:.4f} (best {best:.4f}, gap {gap:+.2e}), {report.starts_run} starts, {wall:.2f} s ({row['ratio']:.1f}x one local solve){others}")
    if bare is not None:
        bare["after_s"] = bare_solve_s()
        bare["unit_s"] = unit = (bare["before_s"] + bare["after_s"]) / 2
        for row in rows:
            row["bare_solves"] = row["wall_s"] / unit
            for run in row["runs"]:
                run["bare_solves"] = run["wall_s"] / unit
    table = _table(rows, bare)
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "global_bench.md").write_text(table + "\n")
    return table, rows


def _gap(cost: float, reference: float) -> float:
    """``cost`` above ``reference``, relative to it (to 1e-12 if it is 0); inf for a cost that is not finite."""
    return (cost - reference) / max(abs(reference), 1e-12) if math.isfinite(cost) else math.inf


def _local(row: dict) -> str:
    """The local solve's cost, and its status where it is not a success (an
    inaccurate or unconverged plan's cost is not an optimum to compare)."""
    text = f"{row['local_cost']:.4f}"
    return text if row.get("local_success", True) else f"{text} ({row['local_status']})"


def _others(row: dict) -> str:
    """The other seeds' costs and wall times, a miss marked."""
    return ", ".join(f"{r['seed']}: {r['cost']:.4f}{'' if r['hit'] else ' (miss)'} in {r['wall_s']:.2f} s" for r in row.get("runs", [])[1:])


def _table(rows: list[dict], bare: dict | None = None) -> str:
    """The markdown table and its summary; ``bare``: the careful script's
    solve times before and after (``before_s``, ``after_s``), for a column of
    each search's wall time in its solves and a line against :data:`BOUND_BARE`."""
    several = any(len(r.get("runs", [])) > 1 for r in rows)
    calibrated = bare is not None
    head = "| problem | best known | default cost | gap | local solve cost | starts | converged | distinct | wall [s] |"
    head += " wall [bare solves] |" if calibrated else ""
    head += " x one local solve |" + (" other seeds |" if several else "")
    lines = [head, "|---" * head.count(" |") + "|"]
    for r in rows:
        lines.append(
            f"| {r['name']} | {r['best']:.4f} | {r['cost']:.4f} | {r['gap']:+.1e} | {_local(r)} | {r['starts']} | "
            f"{r['converged']} | {r['distinct']} | {r['wall_s']:.2f} |" + (f" {r['bare_solves']:.0f} |" if calibrated else "")
            + f" {r['ratio']:.1f} |" + (f" {_others(r)} |" if several else "")
        )
    hits = sum(r["hit"] for r in rows)
    walls = sorted(r["wall_s"] for r in rows)
    # the ratios to a local solve that succeeded (to a failed one's time a ratio says little)
    ratios = sorted(r["ratio"] for r in rows if r.get("local_success", True))
    median = statistics.median
    if rows:
        lines.append("")
        failed = len(rows) - len(ratios)
        lines.append(
            f"Reached the best known (reference.json's best_known_cost: the brute-force best, or a cheaper accurate plan found since; within {HIT:g} relative, or better) on {hits} of {len(rows)}; "
            f"wall time median {median(walls):.2f} s, max {walls[-1]:.2f} s"
            + (f"; x one local solve median {median(ratios):.1f}, max {ratios[-1]:.1f}" if ratios else "")
            + (f" (of the {len(ratios)} whose local solve succeeded)." if failed and ratios else ".")
        )
    runs = [run for r in rows for run in r.get("runs", [])]
    if several:
        seeds = sorted({run["seed"] for run in runs})
        per_seed = ", ".join(f"{sum(run['hit'] for run in runs if run['seed'] == s)} at seed {s}" for s in seeds)
        every = sorted(run["wall_s"] for run in runs)
        lines.append(
            f"Over seeds {', '.join(map(str, seeds))}: {sum(run['hit'] for run in runs)} of {len(runs)} searches reached it ({per_seed}); "
            f"wall time median {median(every):.2f} s, max {every[-1]:.2f} s, {sum(w > BOUND_S for w in every)} over {BOUND_S:g} s."
        )
    if runs and all("brute_force_hit" in run for run in runs):
        lines.append(
            f"Against the brute-force best alone (reference.json's best_cost, the issue's reference): {sum(run['brute_force_hit'] for run in runs)} of "
            f"{len(runs)} searches within {HIT:g} relative, or better."
        )
    if runs and all("ratio" in run for run in runs):
        # Against a local solve that failed (inaccurate, violating a limit) the ratio says little: counted apart.
        fair = [run for r in rows if r.get("local_success", True) for run in r.get("runs", [])]
        lines.append(
            f"Within {BOUND_LOCAL:g} times one local solve: {sum(run['ratio'] <= BOUND_LOCAL for run in fair)} of the {len(fair)} searches "
            f"whose local solve succeeded" + (f" ({len(runs) - len(fair)} more against a local solve that failed)." if len(fair) < len(runs) else ".")
        )
    if calibrated and runs:
        solves = sorted(run["bare_solves"] for run in runs)
        lines.append(
            f"The careful bare script solved the basic reach (N = 50) in {bare['before_s'] * 1e3:.1f} ms before the run and "
            f"{bare['after_s'] * 1e3:.1f} ms after ({BRIEF_BARE_S * 1e3:g} ms on the brief's machine); a bare solve is their mean. "
            f"The issue's {BOUND_S:g} s there are {BOUND_BARE:.1f} of its solves, {BOUND_BARE * bare['unit_s']:.2f} s here: "
            f"{sum(s <= BOUND_BARE for s in solves)} of {len(solves)} searches within that; median {median(solves):.0f} solves, max {solves[-1]:.0f}."
        )
    return "\n".join(lines)
