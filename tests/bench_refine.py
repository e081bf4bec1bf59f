"""Refinement's figures for docs/accuracy.md (not collected by pytest; about a minute):

    .venv/bin/python tests/bench_refine.py

For two long swings with a free duration, from a uniform start mesh of 20 intervals:
the refined mesh's interval count against the smallest uniform mesh that meets the
same tolerance (found by bisection), and the time refinement takes (its re-solves,
builds and audits) against a solve of the final mesh from scratch in a fresh
process (its build included), by the local search with its default starts and
with one start. (The global search's default budget, up to 30 s, would make
the ratio smaller still.)
"""

import dataclasses
import json
import subprocess
import sys
import time

from armopt.planner import solve
from armopt.problem import load_problem, parse_problem
from armopt.refine import refine

SWING_UP = dict(
    name="swing_up",
    arm={"lengths": [1.0, 1.0], "masses": [1.0, 1.0]},
    start={"q": [-1.5707963, -1.5707963]},
    goal={"q": [1.5707963, 1.5707963]},
    duration={"free": True, "min": 0.5, "max": 4.0, "guess": 2.0},
    cost={"effort": 1.0, "time": 5.0},
    limits={"torque": [30, 15]},
    transcription={"intervals": 20},
)


def with_transcription(problem, **changes):
    return problem.with_changes(transcription=dataclasses.replace(problem.transcription, **changes))


def cases():
    return {
        "free_duration.yaml": with_transcription(load_problem("problems/free_duration.yaml"), intervals=20),
        "swing-up": parse_problem(SWING_UP, "<swing-up>"),
    }


def cold(name, intervals, mesh, starts):
    """A solve of the final mesh in a fresh process: (seconds, local error)."""
    code = (
        "import sys, time, json; sys.path.insert(0, 'tests'); import bench_refine as b; "
        f"p = b.with_transcription(b.cases()[{name!r}], intervals={intervals}, mesh={tuple(float(f) for f in mesh)!r}, refine=False); "
        "from armopt.planner import solve; t = time.perf_counter(); "
        f"plan = solve(p, mode='local', starts={starts}); print(json.dumps([time.perf_counter() - t, plan.audit.local_error]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return json.loads(out.splitlines()[-1])


def smallest_uniform(problem, tolerance, low, high):
    """The fewest uniform intervals whose plan meets ``tolerance`` (bisection in [low, high])."""

    def meets(N):
        return solve(with_transcription(problem, intervals=N, refine=False), mode="local").audit.local_error <= tolerance

    assert meets(high) and not meets(low)
    for _ in range(20):
        if high - low <= 1:
            break
        middle = (low + high) // 2
        low, high = (low, middle) if meets(middle) else (middle, high)
    return high


def main():
    for name, problem in cases().items():
        start = solve(with_transcription(problem, refine=False), mode="local")
        started = time.perf_counter()
        plan = refine(problem, start)
        refine_s = time.perf_counter() - started
        tol = problem.transcription.tolerance
        uniform = smallest_uniform(problem, tol, plan.intervals // 4, 4 * plan.intervals)
        multi, _ = cold(name, plan.intervals, plan.mesh, "None")
        single, _ = cold(name, plan.intervals, plan.mesh, 1)
        meshes = " -> ".join(f"{m['intervals']} ({m['local_error']:.1e} rad)" for m in plan.refinement["meshes"])
        print(f"{name}: {plan.status}, local error {plan.audit.local_error:.2e} rad <= {tol:g}; meshes {meshes}")
        print(f"  intervals: refined {plan.intervals}, uniform needs {uniform}: ratio {plan.intervals / uniform:.2f}")
        print(
            f"  time: refinement {refine_s:.2f} s; final mesh from scratch {multi:.2f} s (local search, default starts), "
            f"{single:.2f} s (one start): ratios {refine_s / multi:.2f}, {refine_s / single:.2f}"
        )


if __name__ == "__main__":
    main()
