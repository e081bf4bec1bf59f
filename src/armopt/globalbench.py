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
  cache, so both include their construction.

With ``seeds`` (``--seeds 0,1,2``) each problem's search runs once per seed:
the table's row is the first seed's, and a column and the summary say how the
others did. One seed's hit can be luck (the random starts and the hops differ
from seed to seed); the share over several seeds is the search's hit rate.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

from . import nlp
from .planner import solve
from .problem import load_problem

#: A search reaches the best known when its cost is within this (relative).
HIT = 1e-3


def run_global(folder: Path = Path("bench/global"), out: Path | None = None, names: list[str] | None = None, progress=print,
               seeds: tuple[int, ...] | None = None) -> tuple[str, list[dict]]:
    """Measure every problem of ``folder`` (or those in ``names``), the search
    once per seed of ``seeds`` (None: once, at the problem's own
    ``search.seed``); returns the markdown table and the rows (the first
    seed's, each with ``runs``: every seed's). Writes ``out/global_bench.md``
    if ``out``."""
    folder = Path(folder)
    seeds = (None,) if not seeds else tuple(int(s) for s in seeds)
    reference = json.loads((folder / "reference.json").read_text())["problems"]
    rows = []
    for path in sorted(folder.glob("*.yaml")):
        name = path.stem
        if name not in reference or (names and name not in names):
            continue
        problem = load_problem(path)
        best = float(reference[name].get("best_known_cost", reference[name]["best_cost"]))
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
            gap = (plan.cost - best) / abs(best) if math.isfinite(plan.cost) else math.inf
            runs.append({"seed": plan.search.seed if seed is None else seed, "plan": plan, "cost": plan.cost, "gap": gap, "hit": gap <= HIT, "wall_s": wall})
        plan, gap, wall = runs[0]["plan"], runs[0]["gap"], runs[0]["wall_s"]
        report = plan.search
        row = {
            "name": name,
            "best": best,
            "cost": plan.cost,
            "gap": gap,
            "hit": gap <= HIT,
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
    table = _table(rows)
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "global_bench.md").write_text(table + "\n")
    return table, rows


def _local(row: dict) -> str:
    """The local solve's cost, and its status where it is not a success (an
    inaccurate or unconverged plan's cost is not an optimum to compare)."""
    text = f"{row['local_cost']:.4f}"
    return text if row.get("local_success", True) else f"{text} ({row['local_status']})"


def _others(row: dict) -> str:
    """The other seeds' costs and wall times, a miss marked."""
    return ", ".join(f"{r['seed']}: {r['cost']:.4f}{'' if r['hit'] else ' (miss)'} in {r['wall_s']:.2f} s" for r in row.get("runs", [])[1:])


def _table(rows: list[dict]) -> str:
    several = any(len(r.get("runs", [])) > 1 for r in rows)
    head = "| problem | best known | default cost | gap | local solve cost | starts | converged | distinct | wall [s] | x one local solve |"
    lines = [head + (" other seeds |" if several else ""), "|---|---|---|---|---|---|---|---|---|---|" + ("---|" if several else "")]
    for r in rows:
        lines.append(
            f"| {r['name']} | {r['best']:.4f} | {r['cost']:.4f} | {r['gap']:+.1e} | {_local(r)} | {r['starts']} | "
            f"{r['converged']} | {r['distinct']} | {r['wall_s']:.2f} | {r['ratio']:.1f} |" + (f" {_others(r)} |" if several else "")
        )
    hits = sum(r["hit"] for r in rows)
    walls = sorted(r["wall_s"] for r in rows)
    ratios = sorted(r["ratio"] for r in rows)
    if rows:
        lines.append("")
        lines.append(
            f"Reached the best known (reference.json's best_known_cost: the brute-force best, or a cheaper accurate plan found since; within {HIT:g} relative, or better) on {hits} of {len(rows)}; "
            f"wall time median {walls[len(walls) // 2]:.2f} s, max {walls[-1]:.2f} s; "
            f"x one local solve median {ratios[len(ratios) // 2]:.1f}, max {ratios[-1]:.1f}."
        )
    if several:
        runs = [run for r in rows for run in r["runs"]]
        seeds = sorted({run["seed"] for run in runs})
        per_seed = ", ".join(f"{sum(run['hit'] for run in runs if run['seed'] == s)} at seed {s}" for s in seeds)
        every = sorted(run["wall_s"] for run in runs)
        lines.append(
            f"Over seeds {', '.join(map(str, seeds))}: {sum(run['hit'] for run in runs)} of {len(runs)} searches reached it ({per_seed}); "
            f"wall time median {every[len(every) // 2]:.2f} s, max {every[-1]:.2f} s, {sum(w > 3.0 for w in every)} over 3 s."
        )
    return "\n".join(lines)
