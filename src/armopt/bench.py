"""``armopt bench``: accuracy and speed of the planner, measured on this machine.

Every figure it prints is measured in the same run, including a reference: a
bare, careful CasADi script of the same reach (Hermite-Simpson, separated form,
explicit dynamics, one SX NLP), so the comparison is on the same machine.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np

from . import dynamics, nlp
from .planner import solve
from .problem import parse_problem

BASIC = {
    "name": "bench",
    "arm": {"lengths": [1.0, 1.0], "masses": [1.0, 1.0], "gravity": 9.81},
    "start": {"xy": [1.2, -0.6]},
    "goal": {"xy": [-0.4, 1.3]},
    "duration": 1.0,
    # Speed is that of one local solve; the global search has its own bench (--global).
    "search": {"mode": "local"},
}


def problem(method="hermite-simpson", intervals=50, degree=None, solver="ipopt", jit="auto", **changes):
    """The basic reach at N on ``method`` and ``solver``; ``jit`` as ``transcription.jit``
    (the default ``auto``: what a user gets, compiled where there is a compiler)."""
    data = dict(BASIC, **changes)
    # A fixed mesh: the bench measures the schemes and solvers at N, not the refinement.
    tr = {"method": method, "intervals": intervals, "solver": solver, "jit": jit, "refine": False}
    if degree:
        tr["degree"] = degree
    data["transcription"] = tr
    return parse_problem(data, source="<bench>")


@contextlib.contextmanager
def fatrop_in_process():
    """fatrop solved in this process, as in a batch worker, while the bench
    times it: its problems are known to converge, and the forked child that
    bounds a fatrop solve elsewhere (run.FATROP_IN_CHILD) would be timed too
    and would keep fatrop's statistics from this process's solver."""
    from . import run

    before = run.FATROP_IN_CHILD
    run.FATROP_IN_CHILD = False
    try:
        yield
    finally:
        run.FATROP_IN_CHILD = before


def _best_of(fn, repeats):
    times = []
    result = None
    for _ in range(repeats):
        started = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - started)
    return min(times), result


def bare_script(intervals=50):
    """The reference: what a careful user writes by hand. Returns (build_s, solve_s, cost)."""
    started = time.perf_counter()
    N, T = intervals, 1.0
    h = T / N
    from .arm import Arm

    arm = Arm()
    p = arm.parameters
    qs, qg = arm.ik((1.2, -0.6)), arm.ik((-0.4, 1.3))
    X, U = ca.SX.sym("X", 4, N + 1), ca.SX.sym("U", 2, N + 1)
    Xm, Um = ca.SX.sym("Xm", 4, N), ca.SX.sym("Um", 2, N)
    F = [dynamics.ode(X[:, k], U[:, k], p) for k in range(N + 1)]
    g, J = [], 0
    for k in range(N):
        fm = dynamics.ode(Xm[:, k], Um[:, k], p)
        g.append(Xm[:, k] - (X[:, k] + X[:, k + 1]) / 2 - h / 8 * (F[k] - F[k + 1]))
        g.append(X[:, k + 1] - X[:, k] - h / 6 * (F[k] + 4 * fm + F[k + 1]))
        J += h / 6 * (ca.sumsqr(U[:, k]) + 4 * ca.sumsqr(Um[:, k]) + ca.sumsqr(U[:, k + 1]))
    g += [X[:, 0] - ca.DM([*qs, 0, 0]), X[:, N] - ca.DM([*qg, 0, 0])]
    x = ca.vertcat(ca.vec(X), ca.vec(U), ca.vec(Xm), ca.vec(Um))
    solver = ca.nlpsol("bare", "ipopt", {"x": x, "f": J, "g": ca.vertcat(*g)}, {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes"}})
    build = time.perf_counter() - started
    solve_s, solution = _best_of(lambda: solver(x0=0, lbg=0, ubg=0), 7)
    return build, solve_s, float(solution["f"])


#: The best bare CasADi + IPOPT script of the basic reach we can write, as a
#: standalone program (it imports only casadi and numpy, so it can be timed in a
#: fresh process too): closed-form M, c, G typed in, explicit dynamics,
#: Hermite-Simpson in separated form, one SX NLP, IPOPT's exact Hessian, and a
#: good guess (a quintic in joint space, torques by inverse dynamics along it).
CAREFUL_SCRIPT = """
import math, time
import casadi as ca
import numpy as np

l1 = l2 = 1.0; m1 = m2 = 1.0; g = 9.81

def ik(x, y):
    c = (x * x + y * y - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    rel = math.acos(max(-1.0, min(1.0, c)))
    q1 = math.atan2(y, x) - math.atan2(l2 * math.sin(rel), l1 + l2 * math.cos(rel))
    return np.array([q1, q1 + rel])

def terms(q, qd):
    s, c = ca.sin(q[1] - q[0]), ca.cos(q[1] - q[0])
    a, b, d = (m1 / 3 + m2) * l1 ** 2, m2 * l1 * l2 / 2 * c, m2 * l2 ** 2 / 3
    bias = ca.vertcat(-(m2 * l1 * l2 / 2) * s * qd[1] ** 2, (m2 * l1 * l2 / 2) * s * qd[0] ** 2)
    grav = ca.vertcat((m1 / 2 + m2) * g * l1 * ca.cos(q[0]), m2 * g * l2 / 2 * ca.cos(q[1]))
    return a, b, d, bias, grav

def f(x, u):
    a, b, d, bias, grav = terms(x[:2], x[2:])
    r = u - bias - grav
    det = a * d - b * b
    return ca.vertcat(x[2:], (d * r[0] - b * r[1]) / det, (a * r[1] - b * r[0]) / det)

def formulate(N=50, T=1.0):
    # The end states are the NLP's parameters: one build serves every reach of this arm.
    h = T / N
    X, U = ca.SX.sym("X", 4, N + 1), ca.SX.sym("U", 2, N + 1)
    Xm, Um = ca.SX.sym("Xm", 4, N), ca.SX.sym("Um", 2, N)
    P = ca.SX.sym("P", 8)
    F = [f(X[:, k], U[:, k]) for k in range(N + 1)]
    cons, J = [X[:, 0] - P[:4]], 0
    for k in range(N):
        cons.append(Xm[:, k] - (X[:, k] + X[:, k + 1]) / 2 - h / 8 * (F[k] - F[k + 1]))
        cons.append(X[:, k + 1] - X[:, k] - h / 6 * (F[k] + 4 * f(Xm[:, k], Um[:, k]) + F[k + 1]))
        J += h / 6 * (ca.sumsqr(U[:, k]) + 4 * ca.sumsqr(Um[:, k]) + ca.sumsqr(U[:, k + 1]))
    cons.append(X[:, N] - P[4:])
    x = ca.vertcat(ca.vec(X), ca.vec(U), ca.vec(Xm), ca.vec(Um))
    return ca.nlpsol("careful", "ipopt", {"x": x, "p": P, "f": J, "g": ca.vertcat(*cons)},
                     {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes"}})

def guess(qs, qg, N=50, T=1.0):
    # A quintic rest-to-rest motion in joint space, torques by inverse dynamics.
    h = T / N
    def motion(t):
        s = t / T
        d = qg - qs
        q = qs + d * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)
        qd = d * (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / T
        qdd = d * (60 * s - 180 * s ** 2 + 120 * s ** 3) / T ** 2
        a, b, dd, bias, grav = terms(ca.DM(q), ca.DM(qd))
        M = np.array([[float(a), float(b)], [float(b), float(dd)]])
        u = M @ qdd + np.array(bias).ravel() + np.array(grav).ravel()
        return np.concatenate([q, qd]), u
    nodes = [motion(k * h) for k in range(N + 1)]
    mids = [motion((k + 0.5) * h) for k in range(N)]
    x0 = np.concatenate([np.concatenate([n[0] for n in nodes]), np.concatenate([n[1] for n in nodes]),
                         np.concatenate([m[0] for m in mids]), np.concatenate([m[1] for m in mids])])
    return x0, np.concatenate([qs, [0, 0], qg, [0, 0]])

def build(N=50, T=1.0):
    # The basic reach: the solver, its start (guess and end states) and the build time.
    t0 = time.perf_counter()
    solver = formulate(N, T)
    start = guess(ik(1.2, -0.6), ik(-0.4, 1.3), N, T)
    return solver, start, time.perf_counter() - t0

def solve(solver, start):
    x0, p = start
    t1 = time.perf_counter()
    solution = solver(x0=x0, p=p, lbg=0, ubg=0)
    return time.perf_counter() - t1, float(solution["f"]), int(solver.stats()["iter_count"])

def careful(N=50, T=1.0, repeats=7):
    solver, start, build_s = build(N, T)
    runs = [solve(solver, start) for _ in range(repeats)]
    return build_s, [r[0] for r in runs], runs[-1][1], runs[-1][2]

def reaches(ends, N=50, T=1.0):
    # Each (start angles, goal angles) of ``ends`` solved once on one build:
    # [(solve_s, cost, iterations, success)], the guess made outside the timing.
    solver = formulate(N, T)
    out = []
    for qs, qg in ends:
        elapsed, cost, iterations = solve(solver, guess(np.asarray(qs, float), np.asarray(qg, float), N, T))
        out.append((elapsed, cost, iterations, bool(solver.stats()["success"])))
    return out

if __name__ == "__main__":
    started = time.perf_counter()
    build_s, times, cost, iterations = careful(50, 1.0, 1)
    print(f"{time.perf_counter() - started:.6f} {cost:.10f} {iterations}")
"""


def careful_script(intervals=50, repeats=7):
    """Run :data:`CAREFUL_SCRIPT` here: (build_s, [solve_s per repeat], cost, iterations)."""
    namespace: dict = {}
    exec(compile(CAREFUL_SCRIPT, "<careful script>", "exec"), namespace)
    return namespace["careful"](intervals, 1.0, repeats)


def _careful_namespace() -> dict:
    namespace: dict = {"__name__": "careful"}
    exec(compile(CAREFUL_SCRIPT, "<careful script>", "exec"), namespace)
    return namespace


def versus_careful(repeats=15):
    """A repeated ``armopt.solve`` of the basic reach (one local solve, audit
    included, as a user calls it) against the careful script's IPOPT solve, the
    repeats interleaved in one process; medians [s], costs and iterations. Also
    the same solve with ``reuse=True`` (the caller says the structure is solved
    again and again: ``auto`` takes fatrop, in a kept server bounded in time)."""
    careful = _careful_namespace()
    solver, start, careful_build = careful["build"](50, 1.0)
    pr = problem()
    reused = problem(solver="auto")
    nlp.build.cache_clear()
    started = time.perf_counter()
    first = solve(pr)
    first_s = time.perf_counter() - started
    again = solve(reused, reuse=True)
    ours, theirs, reusing, solver_calls = [], [], [], []
    for _ in range(repeats):
        started = time.perf_counter()
        plan = solve(pr)
        ours.append(time.perf_counter() - started)
        solver_calls.append(plan.solve_time_s)
        started = time.perf_counter()
        again = solve(reused, reuse=True)
        reusing.append(time.perf_counter() - started)
        elapsed, careful_cost, careful_iterations = careful["solve"](solver, start)
        theirs.append(elapsed)
    return {
        "armopt_s": float(np.median(ours)), "careful_s": float(np.median(theirs)),
        "armopt_solver_s": float(np.median(solver_calls)),  # its IPOPT call alone, as the careful script's is timed
        "armopt_cost": plan.cost, "careful_cost": careful_cost,
        "armopt_iterations": plan.iterations, "careful_iterations": careful_iterations,
        "armopt_build_s": first.build_time_s, "armopt_first_s": first_s, "careful_build_s": careful_build,
        "reuse_s": float(np.median(reusing)), "reuse_cost": again.cost, "reuse_iterations": again.iterations,
        "reuse_solver": again.solver, "reuse_build_s": again.build_time_s,
    }


def _bytecode_cached(imports: str) -> dict:
    """The environment of a process that runs as installed code does, from
    Python's bytecode cache (without ``PYTHONDONTWRITEBYTECODE``), with the cache
    written first by a process that runs ``imports``."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    subprocess.run([sys.executable, "-c", imports], check=True, capture_output=True, timeout=300, env=env)
    return env


def fresh_processes(repeats=5, problem_file="problems/reach.yaml"):
    """Whole fresh processes, interleaved: ``import armopt``, load, build, solve
    (one local solve) against the careful script's own process (imports, build,
    solve). Medians [s]. Both run as installed code does, from Python's bytecode
    cache (``PYTHONDONTWRITEBYTECODE`` is dropped, and a first import writes it):
    where that variable is set (this machine's environment sets it) every
    process compiles armopt's 40 modules from source, 55 ms more."""
    env = _bytecode_cached("import armopt")
    ours_code = (
        "import time; t = time.perf_counter(); import armopt; "
        f"p = armopt.load_problem({problem_file!r}); plan = armopt.solve(p, mode='local'); "
        "print(time.perf_counter() - t, plan.cost)"
    )
    ours, theirs = [], []
    for _ in range(repeats):
        for code, into in ((ours_code, ours), (CAREFUL_SCRIPT, theirs)):
            started = time.perf_counter()
            subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, timeout=300, env=env)
            into.append(time.perf_counter() - started)
    return {"armopt_process_s": float(np.median(ours)), "careful_process_s": float(np.median(theirs))}


def opti_script(intervals=50, solver="ipopt", degree=3):
    """A second reference: the reach as a plain ``casadi.Opti`` script in the
    style of CasADi's examples (Radau collocation, explicit dynamics, one
    constant torque per interval), laid out stage by stage so that fatrop's
    structure detection accepts it. Returns (solve_s, iterations, cost): the
    best of 7 calls of the solver alone, from Opti's (zero) guess."""
    from .arm import Arm

    arm = Arm()
    p = arm.parameters
    qs, qg = arm.ik(tuple(BASIC["start"]["xy"])), arm.ik(tuple(BASIC["goal"]["xy"]))
    N, h = intervals, BASIC["duration"] / intervals
    C, D, _ = ca.collocation_coeff(ca.collocation_points(degree, "radau"))
    opti = ca.Opti()
    X = [opti.variable(4)]
    J = 0
    for k in range(N):
        U = opti.variable(2)
        Xc = opti.variable(4, degree)
        Z = ca.horzcat(X[k], Xc)
        rates = ca.horzcat(*[dynamics.ode(Xc[:, j], U, p) for j in range(degree)])
        X.append(opti.variable(4))
        opti.subject_to(X[k + 1] == ca.mtimes(Z, D))  # the gap-closing row first
        if k == 0:
            opti.subject_to(X[0] == ca.DM([*qs, 0, 0]))
        opti.subject_to(ca.vec(ca.mtimes(Z, C) - h * rates) == 0)
        J += h * ca.sumsqr(U)
    opti.subject_to(X[N] == ca.DM([*qg, 0, 0]))
    opti.minimize(J)
    if solver == "ipopt":
        opti.solver("ipopt", {"print_time": False, "expand": True}, {"print_level": 0, "sb": "yes"})
    else:
        opti.solver("fatrop", {"print_time": False, "expand": True, "structure_detection": "auto", "fatrop": {"print_level": 0}})
    solution = opti.solve()
    call = opti.to_function("call", [], [opti.f])
    solve_s, _ = _best_of(call, 7)
    return solve_s, int(solution.stats()["iter_count"]), float(solution.value(opti.f))


def opti_scaling(meshes=(25, 50, 100, 200, 400)):
    rows = []
    for N in meshes:
        row = {"intervals": N}
        for solver in ("ipopt", "fatrop"):
            row[f"{solver}_solve_s"], row[f"{solver}_iterations"], row[f"{solver}_cost"] = opti_script(N, solver)
        rows.append(row)
    return rows


def accuracy(meshes=(10, 20, 40, 80, 160)):
    reference = solve(problem("radau", 160, 4)).cost
    rows = []
    for method, degree in (("trapezoidal", None), ("hermite-simpson", None), ("radau", 3)):
        for N in meshes:
            plan = solve(problem(method, N, degree))
            rows.append(
                {
                    "method": method + (f"-{degree}" if degree else ""),
                    "intervals": N,
                    "cost": plan.cost,
                    "relative_error": abs(plan.cost - reference) / reference,
                    "replay_error": plan.replay_error,
                    "solve_ms": plan.solve_time_s * 1e3,
                }
            )
    for method, degree, N in (("hermite-simpson", None, 50), ("radau", 3, 25)):
        plan = solve(problem(method, N, degree))
        rows.append(
            {
                "method": method + (f"-{degree}" if degree else "") + " (target)",
                "intervals": N,
                "cost": plan.cost,
                "relative_error": abs(plan.cost - reference) / reference,
                "replay_error": plan.replay_error,
                "solve_ms": plan.solve_time_s * 1e3,
            }
        )
    return reference, rows


@fatrop_in_process()
def speed(repeats=7):
    out = {}
    for solver in ("ipopt", "fatrop"):
        nlp.build.cache_clear()
        started = time.perf_counter()
        first = solve(problem(solver=solver))
        out[f"{solver}_first_call_s"] = time.perf_counter() - started
        out[f"{solver}_build_s"] = first.build_time_s
        out[f"{solver}_solve_s"] = min(solve(problem(solver=solver)).solve_time_s for _ in range(repeats))
        moved = problem(solver=solver, goal={"xy": [-0.9, 0.9]}, duration=1.3)
        resolve = solve(moved)
        out[f"{solver}_resolve_build_s"] = resolve.build_time_s
        out[f"{solver}_iterations"] = first.iterations
        out[f"{solver}_cost"] = first.cost
    nlp.build.cache_clear()
    expanded = solve(problem(), expand=True)
    out["expanded_build_s"] = expanded.build_time_s
    out["expanded_solve_s"] = min(solve(problem(), expand=True).solve_time_s for _ in range(repeats))
    out["expanded_iterations"] = expanded.iterations
    build, bare_solve, bare_cost = bare_script()
    out.update(bare_build_s=build, bare_solve_s=bare_solve, bare_cost=bare_cost)
    return out


def _interleaved(problems: dict, repeats: int) -> tuple[dict, dict]:
    """Each problem's first plan, and its best solve time of ``repeats``. The
    problems' repeats are interleaved, so a slow spell of the machine hits all alike."""
    first = {key: solve(pr) for key, pr in problems.items()}
    best = {key: plan.solve_time_s for key, plan in first.items()}
    for _ in range(repeats - 1):
        for key, pr in problems.items():
            best[key] = min(best[key], solve(pr).solve_time_s)
    return first, best


@fatrop_in_process()
def scaling(meshes=(25, 50, 100, 200, 400), repeats=5, method="hermite-simpson", degree=None, jit=False):
    """Both solvers on the same transcription at each N."""
    rows = []
    for N in meshes:
        row = {"intervals": N}
        problems = {solver: problem(method, N, degree, solver=solver, jit=jit) for solver in ("ipopt", "fatrop")}
        first, best = _interleaved(problems, repeats)
        for solver, plan in first.items():
            row[f"{solver}_build_s"] = plan.build_time_s
            row[f"{solver}_solve_s"] = best[solver]
            row[f"{solver}_iterations"] = plan.iterations
            row[f"{solver}_cost"] = plan.cost
        rows.append(row)
    return rows


def goals(count=10, seed=0):
    """``count`` reachable goals spread over the workspace (a seeded draw)."""
    rng = np.random.default_rng(seed)
    radius, angle = rng.uniform(0.5, 1.8, count), rng.uniform(-np.pi, np.pi, count)
    return [[round(float(r * np.cos(a)), 3), round(float(r * np.sin(a)), 3)] for r, a in zip(radius, angle)]


@fatrop_in_process()
def speedup_over_goals(meshes=(50, 100, 200, 400), count=10, repeats=3, jit=False):
    """fatrop's speed-up over IPOPT on ``count`` reaches to other goals (HS), per N:
    one reach's iteration counts are luck, the median over several is not."""
    rows = []
    for N in meshes:
        ratios, iterations = [], []
        for goal in goals(count):
            problems = {solver: problem(intervals=N, solver=solver, jit=jit, goal={"xy": goal}) for solver in ("ipopt", "fatrop")}
            first, best = _interleaved(problems, repeats)
            ratios.append(best["ipopt"] / best["fatrop"])
            iterations.append((first["ipopt"].iterations, first["fatrop"].iterations))
        rows.append({
            "intervals": N, "median": float(np.median(ratios)), "min": min(ratios), "max": max(ratios),
            "iterations": (float(np.median([i for i, _ in iterations])), float(np.median([f for _, f in iterations]))),
        })
    return rows


@fatrop_in_process()
def fatrop_breakdown(intervals=400, repeats=5, jit=False):
    """Where fatrop's solve time goes (HS, N = ``intervals``), from its own
    statistics and CasADi's, for the fastest of ``repeats`` solves."""
    from . import run
    from .planner import structure_of

    pr = problem(intervals=intervals, solver="fatrop", jit=jit)
    # The statistics live in the process that solved: not in a forked child.
    in_child, run.FATROP_IN_CHILD = run.FATROP_IN_CHILD, False
    try:
        solve(pr)
        solver = nlp.build(structure_of(pr)).solve_call  # what armopt.run calls
        best = None
        for _ in range(repeats):
            # A function buffer's call counters and times add up over its calls: this solve's are the difference.
            before = solver.stats()
            elapsed = solve(pr).solve_time_s
            if best is None or elapsed < best[0]:
                best = (elapsed, before, solver.stats())
    finally:
        run.FATROP_IN_CHILD = in_child
    elapsed, before, stats = best
    f = stats["fatrop"]
    calls = sum(v - before[k] for k, v in stats.items() if k.startswith("t_wall_nlp"))
    evaluations = sum(f[k] for k in ("eval_cv_time", "eval_grad_time", "eval_hess_time", "eval_jac_time", "eval_obj_time"))
    return {
        "solve": elapsed,
        "iterations": stats["iter_count"],
        "function evaluations (CasADi)": calls,
        "copies into fatrop's blocks": evaluations - calls,
        "Riccati search directions": f["compute_sd_time"],
        "initialisation": f["initialization_time"],
        "rest": elapsed - evaluations - f["compute_sd_time"] - f["initialization_time"],
    }


def _scaling_table(rows):
    return _fmt_table(
        ["N", "IPOPT solve [ms]", "per interval [us]", "fatrop solve [ms]", "per interval [us]", "speed-up", "iterations (I/f)", "per iteration (I/f) [ms]", "build [ms] (I/f)", "cost difference"],
        [
            [
                str(r["intervals"]),
                f"{r['ipopt_solve_s'] * 1e3:.1f}",
                f"{r['ipopt_solve_s'] / r['intervals'] * 1e6:.0f}",
                f"{r['fatrop_solve_s'] * 1e3:.1f}",
                f"{r['fatrop_solve_s'] / r['intervals'] * 1e6:.0f}",
                f"{r['ipopt_solve_s'] / r['fatrop_solve_s']:.2f}x",
                f"{r['ipopt_iterations']}/{r['fatrop_iterations']}",
                f"{r['ipopt_solve_s'] / max(r['ipopt_iterations'], 1) * 1e3:.2f}/{r['fatrop_solve_s'] / max(r['fatrop_iterations'], 1) * 1e3:.2f}",
                f"{r['ipopt_build_s'] * 1e3:.0f}/{r['fatrop_build_s'] * 1e3:.0f}",
                f"{abs(r['ipopt_cost'] - r['fatrop_cost']) / abs(r['ipopt_cost']):.1e}",
            ]
            for r in rows
        ],
    )


def cli_breakdown(problem_file="problems/reach.yaml"):
    """Wall time of ``armopt solve --local`` (one local solve: a global search's
    build and solve times are summed over its processes) and its phases, in a
    fresh process run from Python's bytecode cache (see :func:`fresh_processes`)."""
    code = (
        "import time; t0 = time.perf_counter(); import armopt, armopt.results, armopt.plots; t1 = time.perf_counter();"
        f"p = armopt.load_problem({problem_file!r}); t2 = time.perf_counter();"
        "plan = armopt.solve(p, mode='local'); t3 = time.perf_counter();"
        "import tempfile, pathlib; d = pathlib.Path(tempfile.mkdtemp());"
        "armopt.results.write_plan(plan, d); t4 = time.perf_counter(); armopt.plots.plot_plan(plan, d); t5 = time.perf_counter();"
        "print(t1 - t0, t2 - t1, plan.build_time_s, plan.solve_time_s, t3 - t2 - plan.build_time_s - plan.solve_time_s, t4 - t3, t5 - t4)"
    )
    env = _bytecode_cached("import armopt, armopt.results, armopt.plots")
    started = time.perf_counter()
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300, env=env)
    total = time.perf_counter() - started
    names = ("imports", "load", "build", "solve", "guess+audit", "write", "figures")
    values = dict(zip(names, map(float, result.stdout.split())))
    values["process total"] = total
    return values


def batch_throughput(goals_per_axis=20):
    """A sweep of goals over the workspace on the basic arm, HS N = 50, no figures,
    with 1 and 2 workers as armopt runs it by default (``transcription.jit:
    auto``: compiled where there is a C compiler), and with 2 workers and the
    functions interpreted (``jit: false``); in the same run the careful
    script's IPOPT solve (:data:`CAREFUL_SCRIPT`) of the basic reach (median
    of 15) and of the sweep's own reaches (each once, on one build, from the
    same end states as armopt's: ``careful_goals``), before each batch and after
    the last (after one discarded pass): each row's reference (``careful_s``)
    is the mean of the two around it, since this machine's speed drifts within
    a run (the script's mean over the 400 reaches measured 8.2 to 10.0 ms in
    runs minutes apart)."""
    import tempfile

    import yaml

    from .batch import Options, run_batch

    rows, goals = [], []
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        runs = [(1, "auto"), (2, "auto")] + ([(2, False)] if nlp.has_compiler() else [])
        for jobs, jit in runs:
            spec = {
                "sweep": {
                    "base": dict(BASIC, transcription={"method": "hermite-simpson", "intervals": 50, "jit": jit}),
                    "name": "goals",
                    "grid": {
                        "goal.xy[0]": {"start": -1.4, "stop": 1.4, "num": goals_per_axis},
                        "goal.xy[1]": {"start": -1.4, "stop": 1.4, "num": goals_per_axis},
                    },
                }
            }
            path = folder / f"goals-{jit}.yaml"
            path.write_text(yaml.safe_dump(spec))
            if not rows:
                ends = _sweep_ends(path, spec)
                careful_goals(ends)  # discarded: the first pass warms IPOPT up, as the batches before the later ones do
            goals.append(careful_goals(ends))
            result = run_batch([path], folder / f"j{jobs}{jit}", jobs=jobs, options=Options(), progress=False, figures=False)
            n = result.counts["solved"] + result.counts["failed"]
            solve = sum(float(r["solve_time_s"]) for r in result.rows if r.get("solve_time_s") not in (None, "")) / max(n, 1)
            rows.append({"jobs": jobs, "jit": jit, "problems": n, "wall_s": result.wall_time_s, "rate": n / result.wall_time_s, "mean_solve_s": solve})
    goals.append(careful_goals(ends))
    for row, before, after in zip(rows, goals[:-1], goals[1:]):
        row["careful_s"] = (before["mean_s"] + after["mean_s"]) / 2
    _, careful_solves, _, _ = careful_script(50, repeats=15)
    return rows, float(np.median(careful_solves)), goals


def _sweep_ends(path: Path, spec: dict) -> list:
    """The (start angles, goal angles) of every problem of a sweep, as armopt
    solves them (the goal in its base winding class)."""
    from .searchspace import base_winding, goal_state
    from .sweep import iter_points, parse_sweep

    return [(p.problem.start.q, goal_state(p.problem, base_winding(p.problem))[:2])
            for p in iter_points(parse_sweep(str(path), spec)) if p.problem is not None]


def careful_goals(ends) -> dict:
    """The careful script over the reaches ``ends`` (each solved once on one
    build, the guess made outside the timing): mean and median solve [s],
    mean iterations, how many converged."""
    namespace = _careful_namespace()
    runs = namespace["reaches"](ends)
    times = [r[0] for r in runs]
    return {"count": len(runs), "mean_s": float(np.mean(times)), "median_s": float(np.median(times)),
            "iterations": float(np.mean([r[2] for r in runs])), "converged": sum(r[3] for r in runs)}


def _fmt_table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(rows_i) + " |" for rows_i in rows]
    return "\n".join(lines)


def plot_accuracy(rows, path: Path):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 4), layout="constrained")  # the right panel's label clear of the left one
    axes = fig.subplots(1, 2)
    for method in dict.fromkeys(r["method"] for r in rows if "target" not in r["method"]):
        mine = [r for r in rows if r["method"] == method]
        N = [r["intervals"] for r in mine]
        axes[0].loglog(N, [max(r["relative_error"], 1e-16) for r in mine], "o-", label=method)
        axes[1].loglog(N, [r["replay_error"] for r in mine], "o-", label=method)
    meshes = sorted({r["intervals"] for r in rows if "target" not in r["method"]})
    for order, style in ((2, ":"), (4, "--"), (5, "-.")):
        N = np.array([meshes[0], meshes[-1]], dtype=float)  # over the meshes measured (--quick: 10 to 40)
        axes[0].loglog(N, 1e-1 * (N / meshes[0]) ** -order, style, color="0.6", lw=0.8, label=f"slope -{order}")
    axes[0].set_ylabel("relative cost error")
    axes[1].set_ylabel("replay error at goal [rad]")
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    for ax in axes:
        ax.set_xlabel("intervals N")
        ax.set_xticks(meshes)  # the meshes themselves, as plain numbers (not 2x10^1)
        ax.xaxis.set_major_formatter(ScalarFormatter())
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.suptitle("Mesh refinement on the basic reach (reference: Radau degree 4, N = 160)", fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    return fig


def run_batch_bench(out: Path) -> str:
    rows, bare, goals = batch_throughput()
    text = "### Batch: a sweep of 400 goals, HS N = 50, no figures (wall time includes start-up)\n\n" + _fmt_table(
        ["workers", "problems", "wall [s]", "problems/s", "a worker's time per problem [ms] (wall x workers / problems)", "mean solve [ms]",
         "per problem / careful solve (basic reach)", "careful solve, same goals, around this row [ms]", "per problem / careful solve (same goals)"],
        [
            [str(r["jobs"]) + (", jit: false" if r["jit"] is False else ""), str(r["problems"]), f"{r['wall_s']:.2f}", f"{r['rate']:.1f}", f"{per * 1e3:.1f}",
             f"{r['mean_solve_s'] * 1e3:.1f}", f"{per / bare:.2f}", f"{r['careful_s'] * 1e3:.1f}", f"{per / r['careful_s']:.2f}"]
            for r in rows
            for per in [r["wall_s"] / r["problems"] * r["jobs"]]  # a worker's time per problem [s]
        ],
    ) + (f"\n\nspeed-up from 1 to 2 workers: {rows[1]['rate'] / rows[0]['rate']:.2f}x. The careful script's IPOPT solve in the same run: "
         f"{bare * 1e3:.1f} ms for the basic reach (median of 15); over the sweep's {goals[0]['count']} reaches (each once, from armopt's end states, "
         f"on one build), measured before each batch and after the last: "
         f"{', '.join(format(g['mean_s'] * 1e3, '.1f') for g in goals)} ms mean (each row against the mean of the two around it), "
         f"{np.median([g['median_s'] for g in goals]) * 1e3:.1f} ms median, {goals[0]['iterations']:.1f} iterations mean, "
         f"{goals[0]['converged']} converged. armopt's wall time also holds what the script does not do: the audit, the mesh refinement to the "
         "tolerance where N = 50 misses it, and three files a problem.\n")
    out.mkdir(parents=True, exist_ok=True)
    (out / "batch_bench.md").write_text(text)
    return text


def run(out: Path, quick: bool = False) -> str:
    out = Path(out)
    sections = []
    reference, rows = accuracy((10, 20, 40) if quick else (10, 20, 40, 80, 160))
    plot_accuracy(rows, out / "convergence.png")
    sections.append(f"### Accuracy (reference cost {reference:.10f})\n")
    sections.append(
        _fmt_table(
            ["method", "N", "cost", "relative error", "replay error [rad]", "solve [ms]"],
            [[r["method"], str(r["intervals"]), f"{r['cost']:.10f}", f"{r['relative_error']:.2e}", f"{r['replay_error']:.2e}", f"{r['solve_ms']:.1f}"] for r in rows],
        )
    )
    v = versus_careful(7 if quick else 21)
    f = fresh_processes(2 if quick else 5)
    sections.append("\n### `armopt.solve` against the careful bare script, basic reach, Hermite-Simpson N = 50\n")
    sections.append(
        "The careful script (`armopt.bench.CAREFUL_SCRIPT`): closed-form M, c, G typed in, explicit dynamics, "
        "one SX NLP, IPOPT's exact Hessian, a quintic guess with inverse-dynamics torques. armopt: a repeated "
        "`armopt.solve` as a user calls it (one local solve, audit included). Repeats interleaved, medians.\n"
    )
    sections.append(
        _fmt_table(
            ["", "per call [ms]", "of which the IPOPT call [ms]", "iterations", "cost", "build [ms]", "fresh process: import, build, solve [ms]"],
            [
                ["armopt.solve", f"{v['armopt_s'] * 1e3:.1f}", f"{v['armopt_solver_s'] * 1e3:.1f}", str(v["armopt_iterations"]), f"{v['armopt_cost']:.10f}",
                 f"{v['armopt_build_s'] * 1e3:.0f}", f"{f['armopt_process_s'] * 1e3:.0f}"],
                [f"armopt.solve(..., reuse=True) ({v['reuse_solver']})", f"{v['reuse_s'] * 1e3:.1f}", "", str(v["reuse_iterations"]),
                 f"{v['reuse_cost']:.10f}", "", ""],
                ["careful script (IPOPT solve)", f"{v['careful_s'] * 1e3:.1f}", f"{v['careful_s'] * 1e3:.1f}", str(v["careful_iterations"]), f"{v['careful_cost']:.10f}",
                 f"{v['careful_build_s'] * 1e3:.0f}", f"{f['careful_process_s'] * 1e3:.0f}"],
            ],
        )
    )
    sections.append(
        f"\nRatios: a repeated solve {v['armopt_s'] / v['careful_s']:.2f}x the careful script's solve, its IPOPT call "
        f"{v['armopt_solver_s'] / v['careful_s']:.2f}x "
        f"({v['reuse_s'] / v['careful_s']:.2f}x with reuse=True); a fresh process "
        f"{f['armopt_process_s'] / f['careful_process_s']:.2f}x; costs differ by "
        f"{abs(v['armopt_cost'] - v['careful_cost']) / abs(v['careful_cost']):.1e} relative."
    )
    s = speed(3 if quick else 7)
    sections.append("\n### Speed, Hermite-Simpson N = 50 (best of repeats)\n")
    sections.append(
        _fmt_table(
            ["", "build [ms]", "solve [ms]", "iterations", "re-solve with new data: build [ms]"],
            [
                ["armopt, IPOPT", f"{s['ipopt_build_s'] * 1e3:.0f}", f"{s['ipopt_solve_s'] * 1e3:.1f}", str(s["ipopt_iterations"]), f"{s['ipopt_resolve_build_s'] * 1e3:.0f}"],
                ["armopt, IPOPT, expanded NLP", f"{s['expanded_build_s'] * 1e3:.0f}", f"{s['expanded_solve_s'] * 1e3:.1f}", str(s["expanded_iterations"]), "0"],
                ["armopt, fatrop", f"{s['fatrop_build_s'] * 1e3:.0f}", f"{s['fatrop_solve_s'] * 1e3:.1f}", str(s["fatrop_iterations"]), f"{s['fatrop_resolve_build_s'] * 1e3:.0f}"],
                ["bare CasADi script (IPOPT)", f"{s['bare_build_s'] * 1e3:.0f}", f"{s['bare_solve_s'] * 1e3:.1f}", "", ""],
            ],
        )
    )
    sections.append(f"\nfatrop speed-up over IPOPT: {s['ipopt_solve_s'] / s['fatrop_solve_s']:.2f}x; "
                    f"costs: armopt {s['ipopt_cost']:.10f}, fatrop {s['fatrop_cost']:.10f}, bare {s['bare_cost']:.10f}")
    meshes = (25, 50, 100) if quick else (25, 50, 100, 200, 400)
    repeats = 3 if quick else 7
    sections.append("\n### Scaling with N, Hermite-Simpson (solve time per interval should stay flat)\n")
    sections.append(_scaling_table(scaling(meshes, repeats)))
    compiles = nlp.has_compiler()
    if compiles:
        sections.append("\n### Scaling with N, Hermite-Simpson, functions compiled to C (`transcription.jit`)\n")
        sections.append(_scaling_table(scaling(meshes, repeats, jit=True)))
    else:
        sections.append(f"\n(no C compiler {nlp.compiler()!r}: the compiled-functions table is left out)\n")
    sections.append("\n### Scaling with N, Radau degree 3\n")
    sections.append(_scaling_table(scaling(meshes, repeats, "radau", 3)))
    sections.append("\n### Reference: a plain `casadi.Opti` script (Radau-3, explicit dynamics, constant torque per interval)\n")
    sections.append(
        _fmt_table(
            ["N", "IPOPT solve [ms]", "fatrop solve [ms]", "speed-up", "iterations (I/f)", "cost difference"],
            [
                [
                    str(r["intervals"]),
                    f"{r['ipopt_solve_s'] * 1e3:.1f}",
                    f"{r['fatrop_solve_s'] * 1e3:.1f}",
                    f"{r['ipopt_solve_s'] / r['fatrop_solve_s']:.2f}x",
                    f"{r['ipopt_iterations']}/{r['fatrop_iterations']}",
                    f"{abs(r['ipopt_cost'] - r['fatrop_cost']) / abs(r['ipopt_cost']):.1e}",
                ]
                for r in opti_scaling(meshes)
            ],
        )
    )
    sections.append(f"\n### fatrop's speed-up over IPOPT on {len(goals())} reaches to other goals (Hermite-Simpson)\n")
    spread = []
    for jit in (False, True) if compiles else (False,):
        for r in speedup_over_goals(meshes[1:] if len(meshes) > 3 else meshes, repeats=2 if quick else 3, jit=jit):
            spread.append([str(r["intervals"]), "compiled (jit)" if jit else "interpreted", f"{r['median']:.2f}x",
                           f"{r['min']:.2f}x to {r['max']:.2f}x", f"{r['iterations'][0]:g}/{r['iterations'][1]:g}"])
    sections.append(_fmt_table(["N", "functions", "median speed-up", "range", "median iterations (I/f)"], spread))
    kinds = [("interpreted", False)] + ([("compiled (jit)", True)] if compiles else [])
    breakdowns = [(label, fatrop_breakdown(meshes[-1], repeats, jit)) for label, jit in kinds]
    iterations = breakdowns[0][1]["iterations"]
    sections.append(f"\n### Where fatrop's time goes, Hermite-Simpson N = {meshes[-1]} ({iterations} iterations) [ms]\n")
    columns = [k for k in breakdowns[0][1] if k != "iterations"]
    sections.append(_fmt_table(["functions"] + columns, [[label] + [f"{b[k] * 1e3:.1f}" for k in columns] for label, b in breakdowns]))
    b = cli_breakdown()
    sections.append("\n### `armopt solve problems/reach.yaml --local`, phase by phase [ms]\n")
    sections.append(_fmt_table(list(b), [[f"{v * 1e3:.0f}" for v in b.values()]]))
    text = "\n".join(sections) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench.md").write_text(text)
    return text
