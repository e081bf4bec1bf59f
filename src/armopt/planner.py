"""Planning: from a :class:`Problem` to a :class:`Plan`, audited.

``solve(problem)`` builds (or reuses) the NLP of the problem's structure, fills
in its data, solves from one or several initial guesses, and audits the best
solution: the dynamics defect and the constraints densely between the nodes,
and an open-loop replay of the torques through an accurate integrator.

It reads as problem -> search -> plan: the problem's NLP structure and one
local solve of it (:mod:`armopt.localsolve`), the search across guesses and
classes (:func:`solve` here; the global strategies live in :mod:`armopt.search`),
and the audited plan (:mod:`armopt.plan`) with obstacles cleared
(:mod:`armopt.clearance`) and the mesh refined (:mod:`armopt.refine`). The NLP
itself (:mod:`armopt.nlp`) packs and decodes its own vectors, and running the
solver is :mod:`armopt.run`'s.
"""

from __future__ import annotations

import functools
import math
import os
import sys
import time
import types
from dataclasses import dataclass, replace

import numpy as np

from . import phases
from . import run as running
from . import search, searchspace
from .audit import audit
from .clearance import clear_best
from .localsolve import FATROP_MAX_INTERVALS, LocalSolve, choose_solver, coarse_structure, structure_of  # noqa: F401 (re-exported)
from .plan import Plan, StartOutcome, make_plan, mark_collision
from .problem import Problem, as_problem
from .run import IPOPT_STATUS, SUCCESS, UNIFIED_STATUS, Outcome, run, solve_starts  # noqa: F401 (re-exported)
from .searchspace import Guess, _goal_state, base_winding, candidate_guesses
from .workers import fork_map

# ---------------------------------------------------------------------- the search
#: how many times the mesh is doubled when a plan still collides between the points
MESH_REFINEMENTS = 2


def solve(
    problem: Problem,
    *,
    solver: str | None = None,
    starts: int | None = None,
    workers: int | None = None,
    guess: Guess | None = None,
    solver_options: dict | None = None,
    warm_start: "Plan | None" = None,
    expand: bool = False,
    reuse: bool = False,
    mode: str | None = None,
    seed: int | None = None,
    budget_s: float | None = None,
) -> Plan:
    """Plan ``problem``; returns a :class:`Plan` (never raises for a failed solve).

    ``mode``: ``global`` or ``local`` (default: the problem's ``search.mode``,
    itself ``global`` by default). The global search (:mod:`armopt.search`)
    screens ``starts`` starts (default: its own count) across winding classes,
    shapes and durations on a coarse mesh and refines the best; the problem's
    own ``search.starts``, ``seed`` and ``budget_s`` apply unless given here.
    A problem with nothing to search (a plain fixed-duration reach whose other
    classes are clearly costlier) gets one local solve. ``plan.search`` reports
    what ran. The local mode tries ``starts`` guesses (:func:`armopt.searchspace.candidate_guesses`:
    the base class's, one turn of both joints the other way, other durations of a
    free window, obstacle bumps; default :func:`armopt.searchspace.default_starts`,
    1, or 6 with a free duration or obstacles).

    ``solver``: ``ipopt``, ``fatrop`` or ``auto`` (default: the problem's; see
    :func:`choose_solver`). ``workers``: processes for the starts (default: the
    cores). ``guess``: one explicit initial guess instead (a local solve).
    ``solver_options``: extra options for the solver itself (IPOPT's or fatrop's
    own). With fatrop, a start that fails is solved again with IPOPT, and
    ``plan.fallback`` says so. ``expand``: build the whole NLP in SX and let
    CasADi differentiate it. ``reuse``: this structure will be solved many
    times (``armopt batch`` says so; so can a loop of calls), which lets ``auto``
    pick fatrop (in a server process kept for the next call, bounded in time).
    ``warm_start``: a plan of a neighbouring problem of the same structure whose
    solution is tried first; in a local solve it is kept if it converges, in a
    global search it competes with the search's optima.

    With obstacles, the best optimum that clears every obstacle densely (after
    inflating where it cuts in, :func:`_clear_obstacles_densely`) is kept. If
    none does, the problem is solved again on a mesh of twice the intervals, up
    to ``MESH_REFINEMENTS`` times; a plan that still collides comes back with
    status ``collision`` and ``success`` false (docs/collision.md).
    """
    problem = as_problem(problem)  # a Problem, a problem file's data as a mapping, or a path
    request = _Request(solver, starts, workers, guess, solver_options, warm_start, expand, reuse, mode, seed, budget_s)
    plan = _solve_mesh(problem, request)
    refined = problem
    for _ in range(MESH_REFINEMENTS):
        if plan.status != "collision":
            break
        transcription = refined.transcription
        refined = refined.with_changes(transcription=replace(transcription, intervals=2 * transcription.intervals))
        again = _solve_mesh(refined, replace(request, warm_start=None))
        again.solve_time_s += plan.solve_time_s
        again.message += (
            f" (mesh refined from {problem.transcription.intervals} to {refined.transcription.intervals} intervals:"
            " the coarser plan collided between the points)"
        )
        plan = again
    return plan


@dataclass(frozen=True)
class _Request:
    """:func:`solve`'s keyword arguments, as given (None: the problem's or the default)."""

    solver: str | None
    starts: int | None
    workers: int | None
    guess: Guess | None
    solver_options: dict | None
    warm_start: "Plan | None"
    expand: bool
    reuse: bool
    mode: str | None
    seed: int | None
    budget_s: float | None


def _solve_mesh(problem: Problem, request: _Request) -> Plan:
    """One mesh of :func:`solve`."""
    r, settings = request, problem.search
    mode = r.mode or settings.mode
    if mode not in searchspace.MODES:
        raise ValueError(f"mode must be one of {searchspace.MODES}, got {mode!r}")
    starts = r.starts if r.starts is not None else settings.starts
    seed = settings.seed if r.seed is None else r.seed
    budget = r.budget_s if r.budget_s is not None else (settings.budget_s or searchspace.DEFAULTS.budget_s)
    options = tuple(sorted((r.solver_options or {}).items()))
    workers = r.workers if r.workers is not None else (os.cpu_count() or 1)
    if phases.active(problem):
        mode = "local"  # the search's coarse mesh would not keep the phases (docs/phases.md)
    reason = None if (r.guess is not None or mode == "local") else search.has_alternatives(problem)
    if reason is None:
        def local(solver, warm_start):
            plan = _solve_local(problem, solver, starts if mode == "local" else None, workers, r.guess, options, warm_start, r.expand, r.reuse)
            plan.search = search.SearchReport(
                mode=mode if r.guess is None else "guess",
                reason=None if mode == "local" or r.guess is not None else "nothing to search: no other class or shape is competitive to follow (a guess-based judgement; docs/search.md, Known limits)",
                starts_run=len(plan.starts), converged=sum(s.status in SUCCESS for s in plan.starts),
                optima=[], coarse_intervals=plan.intervals, time_s=plan.solve_time_s, seed=seed,
            )
            return plan, _refined(problem, plan)  # accuracy (issue 13): refine the plan's mesh to the tolerance

        first, plan = local(r.solver, r.warm_start)
        if not plan.success and first.solver == "fatrop" and (r.solver or problem.transcription.solver) == "auto":
            # fatrop, auto's choice for a batch, can land where no mesh makes the
            # plan accurate (measured on the goal map: a cost of 5298 against
            # IPOPT's 550, and 216336 against 400): IPOPT solves it again.
            _, again = local("ipopt", None)
            if again.success or (again.converged and not plan.converged):
                again.fallback = f"fatrop's plan failed ({plan.status}, cost {plan.cost:.6g}); solved again with ipopt"
                again.solve_time_s += plan.solve_time_s
                again.build_time_s += plan.build_time_s
                plan = again
        return plan
    plan, rivals = _solve_global(problem, r.solver, starts, workers, options, r.warm_start, r.expand, r.reuse, seed, budget, reason)
    return _refined_best(problem, plan, rivals, workers)


#: When refining the best optimum to the tolerance moves its cost by more than
#: this (relative), its mesh was too coarse to rank the optima: the rivals
#: within RIVALS_WITHIN of it (at most RIVALS) are refined too, and the cheapest
#: accurate plan wins; so it does when the best's refinement fails. Measured on
#: bench/global (swing-ups over 3 to 6 s): a 60-interval optimum 5% ahead can
#: end 10% behind once both are accurate.
RIVALS_MOVED, RIVALS_WITHIN, RIVALS = 1e-3, 0.3, 3
#: The solver's iterations in each re-solve of a rival's refinement (the plan's
#: own refinement has the structure's). Measured on bench/global's five problems
#: that refine rivals: their converged re-solves took 4 to 73 iterations but one,
#: swingup_serial_free's rival (0, 2), which spent 338 (1.9 s) on its first mesh
#: on the way to 22.10 against the plan's 17.17; capped, it stops at 150 and drops out.
RIVAL_MAX_ITER = 150


def _refined_best(problem: Problem, plan: Plan, rivals: list, workers: int = 1) -> Plan:
    """The global search's plan on a mesh refined to the tolerance, and its
    ``rivals`` (functions that make their plans) too when the refinement
    changed the ranking's premise (see RIVALS_MOVED). In up to ``workers``
    processes, the rivals alongside the best on speculation: they are stopped
    as soon as the best's refinement turns out not to move it."""
    if not (problem.transcription.refine and plan.converged and rivals):
        return _refined(problem, plan)

    def unmoved(refined: Plan) -> bool:  # the mesh ranked the optima as accurate plans would
        return refined.success and abs(refined.cost - plan.cost) <= RIVALS_MOVED * max(1.0, abs(plan.cost))

    started = time.perf_counter()
    jobs = [functools.partial(_refined, problem, plan)] + [functools.partial(_rival_refined, problem, make) for make in rivals]
    results = fork_map(_call, jobs, workers, until=lambda index, result: index == 0 and unmoved(result))
    best = results[0]
    best.search, best.starts = plan.search, plan.starts  # the report stays the planner's one object
    if unmoved(best):
        return best
    tried = [{"class": list(plan.winding), "cost_on_mesh": plan.cost, "cost": best.cost, "intervals": best.intervals, "status": best.status}]
    for rival, accurate in results[1:]:
        if accurate is None:  # converged, if perhaps inaccurate on this mesh
            continue
        tried.append({"class": list(rival.winding), "cost_on_mesh": rival.cost, "cost": accurate.cost, "intervals": accurate.intervals, "status": accurate.status})
        if accurate.success and (not best.success or accurate.cost < best.cost):
            accurate.search, accurate.starts = plan.search, plan.starts
            accurate.message += f"; ranked after refinement: {rival.cost:.6g} on {rival.intervals} intervals, behind {plan.cost:.6g} there"
            accurate.build_time_s = best.build_time_s
            accurate.solve_time_s += best.solve_time_s
            best = accurate
    if plan.search is not None:
        plan.search.refined = tried
        plan.search.time_s += time.perf_counter() - started
    return best


def _call(job):
    return job()


def _rival_refined(problem: Problem, make) -> tuple:
    """A rival's plan, and that plan refined to the tolerance, each re-solve at
    most :data:`RIVAL_MAX_ITER` iterations (None if it did not converge)."""
    rival = make()
    return rival, (_refined(problem, rival, RIVAL_MAX_ITER) if rival.converged else None)


def _rank(outcome: Outcome) -> tuple:
    """Converged before not, then the cheaper first."""
    return (outcome.status not in SUCCESS, outcome.f if math.isfinite(outcome.f) else np.inf)


def _solve_global(problem, solver, starts, workers, options, warm_start, expand, reuse, seed, budget, reason) -> tuple[Plan, list]:
    """The global search's plan on the problem's mesh, and its rivals for
    :func:`_refined_best`: functions that make their plans, only if asked."""
    started = time.perf_counter()
    fine_solver = choose_solver(problem, solver, starts=1, reuse=reuse)
    fine = LocalSolve(problem, structure_of(problem, fine_solver, options, expand, searching=True))
    coarse = LocalSolve(problem, coarse_structure(problem, fine.structure), hold_first=False, bounded=True)
    rescue = None
    if coarse.structure.solver != "ipopt":  # the plain quintics fatrop misses, on IPOPT
        ipopt_options = tuple(sorted(searchspace.DEFAULTS.coarse_options("ipopt").items()))
        rescue = LocalSolve(problem, replace(coarse.structure, solver="ipopt", options=ipopt_options), hold_first=False)
    report = search.global_search(problem, coarse, fine, starts, workers=workers, budget_s=budget, seed=seed, reason=reason, rescue=rescue)
    fallback = None
    if fine.structure.solver == "fatrop" and not any(o.status in SUCCESS for o in report.optima):
        # fatrop lost every refinement: IPOPT refines the same coarse optima.
        fallback = "fatrop did not converge; refined again with ipopt"
        fine = LocalSolve(problem, structure_of(problem, "ipopt", options, expand, searching=True))
        report = search.global_search(problem, coarse, fine, starts, workers=workers, budget_s=budget, seed=seed, reason=reason, screened=report)
    candidates = [(o.outcome, o.guess) for o in report.optima]
    warm_x = _warm_vector(warm_start, fine.built, problem)
    if warm_x is not None:
        duration = float(warm_start.duration) if problem.duration.free else problem.duration.value
        warm_guess = Guess("warm start", duration, base_winding(problem))
        warm = run(fine.built, fine.built.pack(problem, warm_guess.winding, duration), fine.lbx, fine.ubx, warm_x)
        fine.solve_time_s += warm.solve_time_s
        candidates.append((warm, warm_guess))
    if not candidates:  # not one start converged on the coarse mesh: the local solve's own guesses
        local = candidate_guesses(problem, None)
        candidates = list(zip(fine.solve_guesses(local, workers), local))
    ranked = sorted(candidates, key=lambda c: _rank(c[0]))
    outcome, chosen = ranked[0]
    starts_info = [
        StartOutcome(g.label, o.status, o.f, coarse.duration_of(o), o.iterations, o.solve_time_s) for g, o in report.outcomes
    ]
    margins = None
    if problem.obstacles and outcome.status in SUCCESS:
        outcome, chosen, margins, extra = clear_best(fine.built, problem, ranked, fine.lbx, fine.ubx)
        fine.solve_time_s += extra
    build_time = fine.build_time_s + coarse.build_time_s + (rescue.build_time_s if rescue else 0.0)
    solve_time = fine.solve_time_s + coarse.solve_time_s + (rescue.solve_time_s if rescue else 0.0)
    plan = make_plan(fine.built, problem, outcome, chosen, build_time, solve_time, starts_info, fallback)
    plan.obstacle_margins = None if margins is None else margins.tolist()
    mark_collision(plan)
    for optimum in report.optima:  # each optimum as the scheme's polynomial (the figures, the API), and its audit's verdict
        if optimum.status in SUCCESS and optimum.outcome is not None:
            optimum.trajectory = fine.trajectory_of(optimum.outcome, optimum.guess)
            optimum.verdict = audit(problem, optimum.trajectory, _goal_state(problem, optimum.guess.winding)).verdict
    report.time_s = time.perf_counter() - started
    plan.search = report
    rivals = []
    if not problem.obstacles and outcome.status in SUCCESS:
        within = outcome.f + RIVALS_WITHIN * max(1.0, abs(outcome.f))
        close = [(o, g) for o, g in ranked[1:] if o is not outcome and o.status in SUCCESS and o.f <= within][:RIVALS]
        rivals = [functools.partial(make_plan, fine.built, problem, o, g, 0.0, o.solve_time_s, starts_info, fallback) for o, g in close]
    return plan, rivals


#: The wall time [s] after which a local multi-start begins no more of its guesses
#: (one solve's cap, nlp.MAX_WALL_TIME_S): a sequence of 20 goals has 41 guesses, each
#: up to that cap on 5000 intervals (a fuzzed file ran for more than 9 minutes).
#: The first guess always runs; a guess begun runs to its own cap.
LOCAL_BUDGET_S = 120.0


def _budgeted_starts(built, problem, guesses, lbx, ubx, workers) -> list:
    """:func:`armopt.run.solve_starts` within LOCAL_BUDGET_S (None for a guess not
    begun), the first guess run whatever the budget."""
    outcomes = solve_starts(built, problem, guesses, lbx, ubx, workers, deadline=time.monotonic() + LOCAL_BUDGET_S)
    if outcomes and outcomes[0] is None:
        outcomes[0] = solve_starts(built, problem, guesses[:1], lbx, ubx, 1)[0]
    return outcomes


def _solve_local(problem, solver, starts, workers, guess, options, warm_start, expand, reuse) -> Plan:
    """The local multi-start's few guesses (:func:`armopt.searchspace.candidate_guesses`), or one given guess, solved on the problem's mesh."""
    candidates = phases.candidate_guesses if phases.active(problem) else candidate_guesses
    guesses = [guess] if guess is not None else searchspace.passable(problem, candidates(problem, starts), winding=lambda g: g.winding)
    solver = choose_solver(problem, solver, starts=len(guesses), reuse=reuse)
    local = LocalSolve(problem, structure_of(problem, solver, options, expand))
    built, lbx, ubx, build_time = local.built, local.lbx, local.ubx, local.build_time_s
    warm_x = _warm_vector(warm_start, built, problem)
    if warm_x is not None:
        # A neighbour's solution as the one initial guess; the default guesses if it fails.
        k0 = base_winding(problem)
        duration = problem.duration.value if not problem.duration.free else float(warm_start.duration)
        warm = run(built, built.pack(problem, k0, duration), lbx, ubx, warm_x)
        if warm.status in SUCCESS:
            label = Guess("warm start", duration, k0)
            info = [StartOutcome(label.label, warm.status, warm.f, duration, warm.iterations, warm.solve_time_s)]
            return mark_collision(make_plan(built, problem, warm, label, build_time, warm.solve_time_s, info))
    outcomes = _budgeted_starts(built, problem, guesses, lbx, ubx, min(workers, len(guesses)))

    fallback = None
    if built.structure.solver == "fatrop" and not any(o.status in SUCCESS for o in outcomes if o is not None):
        ipopt = LocalSolve(problem, structure_of(problem, "ipopt", expand=expand))
        fallback = f"fatrop did not converge ({next(o for o in outcomes if o is not None).message}); solved again with ipopt"
        outcomes = _budgeted_starts(ipopt.built, problem, guesses, ipopt.lbx, ipopt.ubx, min(workers, len(guesses)))
        built, lbx, ubx = ipopt.built, ipopt.lbx, ipopt.ubx
        build_time += ipopt.build_time_s
    planned, skipped = len(guesses), sum(o is None for o in outcomes)
    guesses, outcomes = [g for g, o in zip(guesses, outcomes) if o is not None], [o for o in outcomes if o is not None]

    starts_info = []
    for g, o in zip(guesses, outcomes):
        starts_info.append(StartOutcome(g.label, o.status, o.f, built.duration(problem, o.x), o.iterations, o.solve_time_s))
    ranked = sorted(range(len(outcomes)), key=lambda i: _rank(outcomes[i]))
    best = ranked[0]
    outcome, chosen = outcomes[best], guesses[best]
    solve_time = sum(o.solve_time_s for o in outcomes)
    margins = None
    if problem.obstacles and outcome.status in SUCCESS:
        ranked_pairs = [(outcomes[i], guesses[i]) for i in ranked]
        outcome, chosen, margins, extra = clear_best(built, problem, ranked_pairs, lbx, ubx)
        solve_time += extra
    plan = make_plan(built, problem, outcome, chosen, build_time, solve_time, starts_info, fallback)
    plan.obstacle_margins = None if margins is None else margins.tolist()
    if skipped:
        plan.warnings.append(f"{skipped} of the local multi-start's {planned} guesses not begun: its {LOCAL_BUDGET_S:g} s budget ran out")
    return mark_collision(plan)


def _warm_vector(warm_start: Plan | None, built, problem: Problem):
    """A neighbour's solution as an initial vector of ``built``: as it is on the
    same structure; on the same NLP in Hermite-Simpson's other form (a batch's
    searched and locally solved points differ so), its polynomials on this
    layout; else None."""
    if warm_start is None or warm_start.solution is None or warm_start.structure is None:
        return None
    if warm_start.structure == built.structure:
        return warm_start.solution
    if replace(warm_start.structure, compressed=built.structure.compressed) == built.structure:
        return built.initial_vector(warm_start.trajectory.motion, float(warm_start.duration), built.mesh(problem), problem)
    return None


def _refined(problem: Problem, plan: Plan, max_iter: int | None = None) -> Plan:
    """The plan on a mesh refined to meet ``transcription.tolerance`` (see :mod:`armopt.refine`;
    ``max_iter``: each re-solve's cap, if any)."""
    from .refine import refine

    if not problem.transcription.refine:
        return plan
    return phases.refine(problem, plan) if phases.active(problem) else refine(problem, plan, max_iter=max_iter)


class _Planner(types.ModuleType):
    """``planner.FATROP_IN_CHILD`` reads and sets :data:`armopt.run.FATROP_IN_CHILD`,
    where the solver-running machinery now lives (batch workers and benchmarks set it)."""

    @property
    def FATROP_IN_CHILD(self) -> bool:
        return running.FATROP_IN_CHILD

    @FATROP_IN_CHILD.setter
    def FATROP_IN_CHILD(self, value: bool) -> None:
        running.FATROP_IN_CHILD = value


sys.modules[__name__].__class__ = _Planner
