"""The figures of issue 12 (docs/collision.md, "Measured"): ``python -m armopt.collisionbench``.

1. The dense clearance of every bundled problem with obstacles, solved as the CLI does.
2. Whole arm against the tip alone on ``problems/obstacle.yaml``: the costs, and how deep
   the tip-only plan's links run into the post.
3. The solve time of the whole-arm NLP against the tip-only one at N = 60, from the same
   guesses, with interleaved repeats, as a ratio within one run (the machine is shared).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
from pathlib import Path

from . import geometry
from .planner import solve
from .problem import load_problem
from .searchspace import candidate_guesses

ROOT = Path(__file__).resolve().parents[2]


def _dense(plan) -> float:
    return float(geometry.clearance(plan.problem, plan.trajectory.state(plan.trajectory.sample(100))[:, :2]).min())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--intervals", type=int, default=60)
    args = parser.parse_args(argv)

    print("dense clearance [m] (100 samples per interval) of each bundled problem with obstacles:")
    for path in sorted((ROOT / "problems").glob("*.yaml")):
        problem = load_problem(path)
        if problem.obstacles:
            plan = solve(problem)
            print(f"  {path.name:<22} {plan.status:<9} cost {plan.cost:10.4f}  clearance {_dense(plan):+.2e}  ({plan.audit.contact.describe()})")

    problem = load_problem(ROOT / "problems" / "obstacle.yaml")
    arm, tip = solve(problem), solve(problem.with_changes(collision="end-effector"))
    inside = float(geometry.clearance(problem, tip.trajectory.state(tip.trajectory.sample(40))[:, :2]).min())
    print(f"obstacle.yaml: whole arm {arm.cost:.4f}, tip only {tip.cost:.4f} (its links' clearance {inside:+.3f} m)")

    sized = problem.with_changes(transcription=dataclasses.replace(problem.transcription, intervals=args.intervals))
    variants = {"end-effector": sized.with_changes(collision="end-effector"), "arm": sized}
    for solver in ("ipopt", "fatrop"):
        guesses = {name: candidate_guesses(p, 1)[0] for name, p in variants.items()}
        for name, p in variants.items():  # build outside the timing
            solve(p, solver=solver, guess=guesses[name])
        times = {name: [] for name in variants}
        first = {name: [] for name in variants}
        iterations = {}
        for _ in range(args.repeats):
            for name, p in variants.items():
                plan = solve(p, solver=solver, guess=guesses[name])
                times[name].append(plan.solve_time_s)
                first[name].append(plan.starts[0].solve_time_s)
                iterations[name] = (plan.starts[0].iterations, plan.status)
        for label, table in (("the NLP from the guess", first), ("with the dense clearing", times)):
            medians = {name: statistics.median(v) for name, v in table.items()}
            print(
                f"N = {args.intervals}, {solver}, {label}: tip only {medians['end-effector'] * 1e3:.1f} ms, "
                f"whole arm {medians['arm'] * 1e3:.1f} ms: ratio {medians['arm'] / medians['end-effector']:.2f} "
                f"(median of {args.repeats} interleaved; iterations {iterations['end-effector'][0]} and {iterations['arm'][0]})"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
