r"""Mesh refinement: re-solve a plan on meshes fitted to its error until every
interval meets ``transcription.tolerance`` (docs/accuracy.md).

Each interval's local error ``e_k`` [rad] (:func:`armopt.audit.local_errors`)
behaves like ``c_k h_k^m``, with ``m`` the order of the scheme's local error
over an interval (measured: 3 for trapezoidal, 4 for Hermite-Simpson, ``d + 1``
for Radau of degree ``d``). From the errors of one mesh, the density ``c_k``
gives the step ``g(t) = (safety * tol / c(t))^(1/m)`` that would meet the
tolerance near ``t``; the next mesh has ``ceil(\int dt / g)`` intervals whose
points equidistribute ``1/g`` (so each carries about the same error, the
GPOPS-II and PSOPT idea with the interval count predicted rather than grown one
split at a time). Moving points on the same interval count changes only NLP
parameters, so it needs no rebuild; a new count builds once. Each solve is warm
started from the previous plan's polynomials. Bounded by ``rounds`` and by the
cap on the intervals; a plan that still misses the tolerance keeps the status
``inaccurate``.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from .clearance import clear_densely
from .localsolve import FATROP_MAX_INTERVALS, built_for, capped_structure
from .plan import Plan, make_plan
from .layout import node_fractions
from .run import SUCCESS, run
from .problem import Problem
from .searchspace import Guess, base_winding

#: aim each interval at this fraction of the tolerance, so one round usually suffices
SAFETY = 0.5
#: per round an interval is split into at most this many, or merged from at most this many
MAX_SPLIT, MAX_MERGE = 8.0, 2.0
#: up to this growth of the interval count, the points are moved first (no rebuild)
GROWTH = 1.15
#: The wall time [s] of one re-solve (IPOPT's ``max_wall_time``, which it
#: checks between iterations; fatrop is stopped at it where it runs in a
#: process of its own, and in a batch's worker by the batch's time limit). A
#: re-solve starts from a converged plan's polynomials. On the goal map's local
#: solves (634 goals, 394 re-solves) the converged ones took at most 3.4 s (280
#: iterations), while the two that failed spent 49 s (500 iterations, 0.1 s
#: each on diverging iterates) and 120 s (IPOPT's own limit), 169 of the 175
#: s that the re-solves took: plans that fatrop had left at a costly optimum
#: (4749 against IPOPT's 1161), refined before the planner solves them again
#: with IPOPT. The bound is a solver option, so it is given only to the
#: re-solves on a new interval count, which build anyway: a re-solve that moves
#: the points on the plan's own count keeps its structure (no rebuild; a
#: bound there cost serial_reach_fixed's local solve 70 ms, 0.18 -> 0.25 s).
REFINE_MAX_WALL_S = 10.0


def local_order(method: str, degree: int | None) -> int:
    """The exponent ``m`` in ``e_k ~ c_k h_k^m`` of the audit's local error."""
    if method == "trapezoidal":
        return 3
    if method == "hermite-simpson":
        return 4
    return int(degree or 3) + 1


def next_mesh(mesh: np.ndarray, errors: np.ndarray, tolerance: float, order: int, cap: int, floor: int = 1) -> np.ndarray:
    """The next mesh (interval fractions, summing to 1) from the errors on ``mesh``.

    ``mesh``, ``errors``: shape (N,) [-, rad]. The count is the predicted need,
    at least ``floor`` and at most ``cap``.
    """
    mesh = np.asarray(mesh, dtype=float)
    # The error an interval would have at the wanted step; noise-level errors
    # are lifted so that an exact interval is merged, not stretched without end.
    errors = np.maximum(np.asarray(errors, dtype=float), 1e-6 * tolerance)
    density = errors / mesh**order
    step = (SAFETY * tolerance / density) ** (1.0 / order)
    step = np.clip(step, mesh / MAX_SPLIT, mesh * MAX_MERGE)
    # Intervals per unit time, piecewise constant over the old mesh.
    weight = mesh / step
    count = int(min(cap, max(floor, math.ceil(weight.sum() - 1e-9))))
    cumulative = np.concatenate([[0.0], np.cumsum(weight)])
    old_breaks = node_fractions(mesh)
    targets = np.linspace(0.0, cumulative[-1], count + 1)
    breaks = np.interp(targets, cumulative, old_breaks)
    breaks[0], breaks[-1] = 0.0, 1.0
    return np.diff(breaks)


def _turns(plan: Plan, problem: Problem) -> tuple:
    """The plan's winding class as the goal's turns per joint (``Guess.winding``)."""
    return tuple(int(a) + int(b) for a, b in zip(plan.winding, base_winding(problem)))


def elbow_cuts(problem: Problem, trajectory, samples: int = 20) -> np.ndarray:
    """How far [rad] the elbow angle ``q2 - q1`` passes below its lower and above
    its upper limit between the collocation points (0 where it does not)."""
    if problem.limits.elbow is None:
        return np.zeros(2)
    q = trajectory.state(trajectory.sample(samples))[:, :2]
    theta = q[:, 1] - q[:, 0]
    low, high = problem.limits.elbow
    return np.maximum(0.0, [float((low - theta).max()), float((theta - high).max())])


def resolve(problem: Problem, previous: Plan, mesh: np.ndarray, elbow_margin=None, max_iter: int | None = None,
            max_wall_time: float | None = None) -> Plan:
    """Solve ``problem`` on ``mesh`` (fractions), warm started from ``previous``.

    Keeps the previous plan's solver (IPOPT above ``FATROP_MAX_INTERVALS``
    when the choice was automatic), turn and obstacle margins; limits stay dense
    and obstacles are cleared densely again on the new mesh. ``elbow_margin``
    [rad] (lower, upper) tightens the elbow limits at the collocation points,
    so that the path between them keeps within the real ones. ``max_iter``: the
    solver's iterations, if fewer than the structure's own (the plan keeps its
    structure: the cap changes no layout); a fatrop solve stopped by it does not
    go on to IPOPT. ``max_wall_time`` [s]: likewise for the wall time (the
    refinement gives :data:`REFINE_MAX_WALL_S` to a new interval count), nor
    does a solve it stops go on to IPOPT.
    """
    N = len(mesh)
    tr = dataclasses.replace(problem.transcription, intervals=N, mesh=tuple(float(f) for f in mesh))
    meshed = problem.with_changes(transcription=tr)
    data = meshed  # what the NLP is given: the elbow limits tightened by the margin
    if elbow_margin is not None and problem.limits.elbow is not None and np.any(elbow_margin):
        low, high = problem.limits.elbow
        middle = (low + high) / 2
        tightened = (min(middle, low + elbow_margin[0]), max(middle, high - elbow_margin[1]))
        data = meshed.with_changes(limits=dataclasses.replace(meshed.limits, elbow=tightened))
    structure = dataclasses.replace(previous.structure, intervals=N)
    if structure.solver == "fatrop" and problem.transcription.solver == "auto" and N > FATROP_MAX_INTERVALS:
        structure = dataclasses.replace(structure, solver="ipopt")
    built, build_time = built_for(capped_structure(structure, max_iter, max_wall_time), problem)
    lbx, ubx = built.bounds(meshed)
    winding = _turns(previous, problem)
    duration = float(previous.duration)
    margins = None if previous.obstacle_margins is None else np.array(previous.obstacle_margins)
    p = built.pack(data, winding, duration, margins)
    x0 = built.initial_vector(previous.trajectory.motion, duration, mesh, problem)
    outcome = run(built, p, lbx, ubx, x0)
    # A cap given here bound it (fatrop's max-iterations comes after max_iter
    # + 1; the wall-time bound as a time limit): no second solver.
    stopped_by_cap = outcome.status not in SUCCESS and (
        (max_iter is not None and outcome.iterations >= max_iter) or (max_wall_time is not None and outcome.status == "time-limit"))
    if outcome.status not in SUCCESS and structure.solver == "fatrop" and not stopped_by_cap:
        structure = dataclasses.replace(structure, solver="ipopt")
        built, extra_build = built_for(capped_structure(structure, max_iter, max_wall_time), problem)
        build_time += extra_build
        lbx, ubx = built.bounds(meshed)
        x0 = built.initial_vector(previous.trajectory.motion, duration, mesh, problem)
        retry = run(built, p, lbx, ubx, x0)
        retry.solve_time_s += outcome.solve_time_s
        outcome = retry
    guess = Guess(previous.best_start, duration, winding)
    solve_time = outcome.solve_time_s
    if problem.obstacles and outcome.status in SUCCESS:
        outcome, margins, extra = clear_densely(built, data, guess, outcome, lbx, ubx)
        solve_time += extra
    plan = make_plan(built, meshed, outcome, guess, build_time, solve_time, previous.starts, previous.fallback)
    plan.structure = structure  # not the cap's: the same layout, and what a warm start compares
    plan.obstacle_margins = None if margins is None else np.asarray(margins).tolist()
    plan.search = previous.search
    return plan


def refine(
    problem: Problem,
    plan: Plan,
    *,
    tolerance: float | None = None,
    max_intervals: int | None = None,
    rounds: int = 6,
    max_iter: int | None = None,
) -> Plan:
    """Refine ``plan`` (a solution of ``problem``) until every interval's local
    error is within ``tolerance`` [rad] (default ``transcription.tolerance``),
    on at most ``max_intervals`` intervals (default ``transcription.max_intervals``,
    else ``max(400, intervals)``), in at most ``rounds`` re-solves, each of at
    most ``max_iter`` solver iterations if given.

    Returns the last converged plan: accurate, or ``inaccurate`` with its
    warnings when the cap or the rounds ran out. ``plan.refinement`` records
    each mesh's interval count, its largest local error [rad], and the time
    spent [s] (solves, builds and audits). A plan that did not converge, or
    that already meets the tolerance, is returned as it is.
    """
    if tolerance is not None:
        problem = problem.with_changes(transcription=dataclasses.replace(problem.transcription, tolerance=tolerance))
    tr = problem.transcription
    cap = max_intervals if max_intervals is not None else tr.interval_cap
    if not plan.converged or plan.audit is None:
        return plan
    if tolerance is not None or plan.audit.tolerance != tr.tolerance:  # judge the plan by the tolerance asked for
        plan = _rejudged(plan, problem)
    started = time.perf_counter()
    order = local_order(tr.method, tr.degree)
    history = [{"intervals": plan.intervals, "local_error": plan.audit.local_error, "status": plan.status, "cost": plan.cost}]
    current = plan
    elbow_margin = np.zeros(2)
    moved_only = False
    stopped = f"{rounds} re-solves ran out"
    for _ in range(rounds):
        violated = current.audit.violated
        cuts = elbow_cuts(problem, current.trajectory) if "elbow" in violated else np.zeros(2)
        if set(violated) - {"elbow"} or (current.audit.accurate and not violated):
            break  # dense limits hold by construction, obstacles are cleared by the planner
        mesh = current.mesh
        if not current.audit.accurate:
            floor = current.intervals  # never fewer intervals: no rebuild for a smaller count
            if moved_only:
                # Moving the points did not suffice: more intervals, at least one
                # per failing interval (else the count predicted from errors just
                # above the tolerance can stay put, and the points move round and
                # round: velocity_free_window, 6 rounds at 93 intervals).
                floor = min(cap, floor + max(1, int(np.sum(current.audit.local_errors > tr.tolerance))))
            mesh = next_mesh(current.mesh, current.audit.local_errors, tr.tolerance, order, cap, floor)
            if len(mesh) <= GROWTH * current.intervals and not moved_only:
                # A few more intervals are predicted: moving the points first
                # needs no rebuild, and usually suffices.
                mesh = next_mesh(current.mesh, current.audit.local_errors, tr.tolerance, order, current.intervals, floor)
        moved_only = len(mesh) == current.intervals
        # The elbow is bounded at the collocation points: bound it there by more
        # than the path cuts between them (as the planner clears obstacles).
        elbow_margin = elbow_margin + np.where(cuts > 0, 1.5 * cuts + 1e-6, 0.0)
        # A new interval count is bounded in wall time (it builds anyway); the
        # points moved on the plan's own count are not (no rebuild).
        bound = REFINE_MAX_WALL_S if len(mesh) != plan.intervals else None
        candidate = resolve(problem, current, mesh, elbow_margin, max_iter, bound)
        history.append({
            "intervals": candidate.intervals,
            "local_error": candidate.audit.local_error if candidate.audit else None,
            "status": candidate.status,
            "cost": candidate.cost,
        })
        if not candidate.converged or candidate.audit is None:
            stopped = f"the re-solve on {candidate.intervals} intervals did not converge ({candidate.status})"
            break
        stalled = (
            candidate.intervals == current.intervals == cap
            and candidate.audit.local_error >= 0.9 * current.audit.local_error
            and not candidate.audit.violated
        )
        current = candidate
        if stalled:
            stopped = f"the cap of {cap} intervals (transcription.max_intervals) is reached"
            break
    if not current.audit.accurate:
        current.warnings.append(f"mesh refinement stopped at {current.intervals} intervals: {stopped}")
    current.refinement = {
        "tolerance": tr.tolerance,
        "max_intervals": cap,
        "meshes": history,
        "elbow_margin": elbow_margin.tolist(),
        "time_s": time.perf_counter() - started,
    }
    if current is not plan:
        current.build_time_s += plan.build_time_s
        current.solve_time_s += plan.solve_time_s
        current.iterations += plan.iterations
    return current


def _rejudged(plan: Plan, problem: Problem) -> Plan:
    """``plan`` audited again against ``problem``'s tolerance."""
    from .audit import audit
    from .searchspace import _goal_state

    plan = dataclasses.replace(plan, problem=problem.with_changes(
        transcription=dataclasses.replace(problem.transcription, intervals=plan.intervals, mesh=tuple(plan.mesh))))
    plan.audit = audit(plan.problem, plan.trajectory, _goal_state(problem, _turns(plan, problem)))
    plan.warnings = list(plan.audit.warnings)
    if plan.converged:
        verdict = plan.audit.verdict
        plan.status, plan.success = (plan.solver_status, True) if verdict == "ok" else (verdict, False)
    return plan
