"""Planning: from a :class:`Problem` to a :class:`Plan`, audited.

``solve(problem)`` builds (or reuses) the NLP of the problem's structure, fills
in its data, solves from one or several initial guesses, and audits the best
solution: the dynamics defect and the constraints densely between the nodes,
and an open-loop replay of the torques through an accurate integrator.

It reads as problem -> search -> plan: the problem's NLP structure and one
local solve of it (:class:`LocalSolve`), the search across guesses and classes
(:func:`solve`; the global strategies live in :mod:`armopt.search`), and the
audited :class:`Plan` with obstacles cleared and the mesh refined. The NLP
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
from dataclasses import dataclass, field, replace

import numpy as np

from . import compiled, geometry, nlp, phases
from . import run as running
from .audit import CLEARANCE_TOLERANCE, OBSTACLE_SAMPLES, Audit, audit
from .errors import ArmoptError, ProblemError
from .problem import Problem, as_problem
from . import search
from .run import IPOPT_STATUS, SUCCESS, UNIFIED_STATUS, Outcome, run, solve_starts  # noqa: F401 (re-exported)
from .search import Guess, _goal_state, base_winding, candidate_guesses
from .trajectory import Trajectory
from .workers import fork_map

#: a converged plan whose audit finds it misses its tolerance, or a limit between the nodes
VERDICT_STATUS = ("inaccurate", "violates-limits")


# ---------------------------------------------------------------------- results
@dataclass
class StartOutcome:
    """One initial guess of a multi-start and what it converged to."""

    label: str
    status: str
    cost: float
    duration: float
    iterations: int
    solve_time_s: float


@dataclass
class Plan:
    """The answer to a :class:`Problem`: status, the trajectory and the audit.

    Arrays are at the mesh nodes ``t`` (shape (N + 1,)): ``q``, ``qd`` shape
    (N + 1, 2) [rad, rad/s], ``tau`` motor torques in the arm's actuation
    (N + 1, 2) [N m]. ``trajectory`` is the scheme's own interpolant, for any time.
    A failed solve keeps its status and its last iterate. A converged solve
    whose audit finds a limit violated between the nodes, or an interval
    above ``transcription.tolerance``, has status ``violates-limits`` or
    ``inaccurate`` and ``success`` False; ``solver_status`` keeps the solver's
    word and ``warnings`` says what is wrong, in words.
    """

    problem: Problem
    status: str
    success: bool
    message: str
    cost: float
    effort: float
    duration: float
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    trajectory: Trajectory
    iterations: int
    build_time_s: float
    solve_time_s: float
    solver: str
    method: str
    intervals: int
    degree: int | None
    audit: Audit | None = None
    starts: list = field(default_factory=list)
    best_start: str = ""
    fallback: str | None = None
    #: the plan's winding class (a, b): whole turns of q1, q2 beyond the nearest class
    winding: tuple = (0, 0)
    #: how much each body's required clearance from each obstacle was raised [m] to clear
    #: them between the nodes: one row per body (link 1, link 2; or the tip), one column per obstacle
    obstacle_margins: list | None = None
    #: what the search ran and the distinct optima it found (armopt.search.SearchReport)
    search: object = None
    #: the NLP's solution vector and the structure it belongs to (for warm starts)
    solution: np.ndarray | None = None
    structure: object = None
    #: the solver's own status (``status`` may be the audit's verdict instead)
    solver_status: str = ""
    #: what the audit found wrong, one line each (empty when the plan is sound)
    warnings: list = field(default_factory=list)
    #: how the mesh was refined (see :mod:`armopt.refine`), or None
    refinement: dict | None = None
    #: with via points or goals: where each was passed, and the segments (armopt.phases.finish)
    phases: dict | None = None

    @property
    def converged(self) -> bool:
        """Whether the solver converged (whatever the audit then found)."""
        return self.solver_status in SUCCESS

    @property
    def mesh(self) -> np.ndarray:
        """Each interval's length as a fraction of the duration, shape (N,)."""
        return np.diff(self.t) / self.duration

    @property
    def jit(self) -> bool:
        """Whether the NLP's functions were compiled to C."""
        return bool(self.structure is not None and self.structure.jit)

    @property
    def max_defect(self) -> float:
        return self.audit.max_defect if self.audit else float("nan")

    @property
    def replay_error(self) -> float:
        return self.audit.replay_error if self.audit else float("nan")

    @property
    def goal_state(self) -> np.ndarray:
        return np.concatenate([self.q[-1], self.qd[-1]])

    def distinct_optima(self, tolerance: float = 1e-6) -> list[StartOutcome]:
        """The converged starts with different costs, best first."""
        found: list[StartOutcome] = []
        for outcome in sorted((s for s in self.starts if s.status in SUCCESS), key=lambda s: s.cost):
            if all(abs(outcome.cost - f.cost) > tolerance * max(1.0, abs(f.cost)) for f in found):
                found.append(outcome)
        return found


# ---------------------------------------------------------------------- the structure and one local solve
#: Above this many intervals IPOPT's iterations win (measured: N = 200 and 400).
FATROP_MAX_INTERVALS = 100


def choose_solver(problem: Problem, solver: str | None = None, starts: int = 1, reuse: bool = False) -> str:
    """The solver for ``problem``: an explicit choice, else the problem's, else ``auto``.

    ``auto`` picks fatrop where it is faster end to end, as measured by
    ``armopt bench``: up to ``FATROP_MAX_INTERVALS`` intervals, when its longer
    construction (at N = 50 about 55 to 65 ms against IPOPT's 35 to 40, at
    N = 100 about 110 against 50) is repaid, that is, for several starts or a structure
    solved again and again (``reuse``, as in a batch). A single one-off solve
    goes to IPOPT. So do free-duration
    problems: their multi-start first holds each duration fixed, which IPOPT
    does with equal bounds and fatrop cannot (it then starts free, and finds
    the better optima less often).
    """
    choice = solver or problem.transcription.solver
    if phases.active(problem):
        # The junction rows are not stage-wise (docs/phases.md): fatrop asked for
        # explicitly is refused rather than replaced behind the user's back.
        if solver == "fatrop":
            raise ProblemError(f"{problem.source or problem.name}: solver fatrop: via points and goal sequences are solved with ipopt (docs/phases.md)")
        return "ipopt"
    if choice != "auto":
        return choice
    fits = problem.transcription.intervals <= FATROP_MAX_INTERVALS and not problem.duration.free
    return "fatrop" if fits and (starts > 1 or reuse) else "ipopt"


def structure_of(problem: Problem, solver: str | None = None, options: tuple = (), expand: bool = False) -> nlp.Structure:
    tr = problem.transcription
    structure = nlp.Structure(
        method=tr.method,
        intervals=tr.intervals,
        degree=tr.degree if tr.method == "radau" else None,
        actuation=problem.arm.actuation,
        free_duration=problem.duration.free,
        obstacles=tuple(o.shape for o in problem.obstacles),
        collision=problem.collision,
        elbow_limits=problem.limits.elbow is not None,
        torque_limits=problem.limits.torque is not None,
        velocity_limits=problem.limits.velocity is not None,
        angle_limits=problem.limits.angles is not None,
        torque_rate_limits=problem.limits.torque_rate is not None,
        solver=solver or choose_solver(problem),
        options=options,
        expand=expand,
        dynamics=tr.dynamics,
        jit=compiles(problem, expand or phases.active(problem)),
    )
    return phases.structure(problem, structure) if phases.active(problem) else structure


def compiles(problem: Problem, casadi_differentiates: bool = False) -> bool:
    """Whether the NLP's functions are compiled (``transcription.jit``): ``auto``
    compiles where the compiled cache serves (armopt supplies the derivatives,
    a compiler and a cache folder: :mod:`armopt.compiled`), not where CasADi
    differentiates the NLP (an expanded one, phases), whose jit costs a second a build."""
    jit = problem.transcription.jit
    if jit == "auto":
        return not casadi_differentiates and compiled.available()
    return bool(jit)


def _built(structure: nlp.Structure, problem: Problem) -> tuple[nlp.Built, float]:
    """The NLP of ``structure`` and its construction time [s] if this call built it (0 if cached)."""
    misses = nlp.build.cache_info().misses
    try:
        built = nlp.build(structure)
    except ArmoptError as error:  # e.g. jit without a compiler: say which problem asked
        raise ProblemError(f"{problem.source or problem.name}: {error}") from None
    return built, (built.build_time_s if nlp.build.cache_info().misses > misses else 0.0)


class LocalSolve:
    """One NLP structure of a problem, built (or cached) with its bounds: how one
    local optimum is found, from guesses or from another structure's solution.
    It is what :func:`armopt.search.global_search` drives."""

    def __init__(self, problem: Problem, structure: nlp.Structure, hold_first: bool = True, bounded: bool = False):
        self.problem = problem
        self.built, self.build_time_s = _built(structure, problem)
        self.lbx, self.ubx = self.built.bounds(problem)
        self.intervals = structure.intervals
        self.solve_time_s = 0.0
        #: a free duration held at the guess's before it goes free (a local
        #: solve's protocol). The screen goes free at once: on the bench set's
        #: free-duration problems, the same or better optima in 10% fewer iterations.
        self.hold_first = hold_first
        #: fatrop's starts always in a worker stopped at the wall-time limit (the screen)
        self.bounded = bounded

    @property
    def structure(self) -> nlp.Structure:
        return self.built.structure

    def solve_guesses(self, guesses, workers: int = 1, deadline: float | None = None) -> list:
        outcomes = solve_starts(self.built, self.problem, guesses, self.lbx, self.ubx, workers, deadline=deadline, hold_first=self.hold_first,
                                bounded=self.bounded)
        self.solve_time_s += sum(o.solve_time_s for o in outcomes if o is not None)
        return outcomes

    def duration_of(self, outcome) -> float:
        return self.built.duration(self.problem, outcome.x)

    def trajectory_of(self, outcome, guess: Guess) -> Trajectory:
        duration = self.duration_of(outcome)
        return self.built.trajectory(outcome.x, self.built.pack(self.problem, guess.winding, duration), duration)

    def polish(self, source: "LocalSolve", pairs: list, workers: int = 1) -> list[Outcome]:
        """Each ``(guess, outcome)`` of ``source`` (another mesh) solved on this
        structure from that solution, interpolated by its own polynomials (a free
        duration starts free at that solution's); from the guess itself when
        that fails, or when the outcome is ``None``. In up to ``workers``
        processes, each solve at most :data:`POLISH_MAX_ITER` iterations."""
        options = dict(self.structure.options)
        options["max_iter"] = min(int(options.get("max_iter", POLISH_MAX_ITER)), POLISH_MAX_ITER)
        options["max_wall_time"] = min(float(options.get("max_wall_time", POLISH_MAX_WALL_S)), POLISH_MAX_WALL_S)
        capped = LocalSolve(self.problem, replace(self.structure, options=tuple(sorted(options.items()))), self.hold_first)
        self.build_time_s += capped.build_time_s
        # IPOPT keeps to the wall-time limit itself; fatrop is stopped by the pool,
        # in a worker of its own even where one process would do (a batch worker).
        fatrop = capped.structure.solver == "fatrop"
        outcomes = fork_map(functools.partial(_polish_one, capped, source), pairs, workers,
                            POLISH_MAX_WALL_S if fatrop else None, functools.partial(_polish_stopped, capped), isolate=fatrop)
        self.solve_time_s += sum(o.solve_time_s for o in outcomes)
        return outcomes

    def adopt(self, source: "LocalSolve", outcome: Outcome, guess: Guess) -> Outcome:
        """``source``'s ``outcome`` in this structure's vector layout (its
        trajectory on this mesh), the rest of it as it is."""
        x = self._vector_of(source, outcome, guess)
        return replace(outcome, x=x)

    def _vector_of(self, source: "LocalSolve", outcome: Outcome, guess: Guess) -> np.ndarray:
        trajectory = source.trajectory_of(outcome, guess)
        return self.built.initial_vector(trajectory.motion, trajectory.duration, self.built.mesh(self.problem), self.problem)


#: The iterations of one polishing solve: measured on bench/global, the
#: converged ones took at most 89 (from a coarse optimum or the local solve's
#: guess); the local solve's guess of obstacle_mars_free spun 626 and failed.
POLISH_MAX_ITER = 150
#: ... and its wall time [s]: such a solve takes well under a second; fatrop
#: spun on a goal of the goal map (0.6, -0.8) until the batch's 300 s
POLISH_MAX_WALL_S = 10.0


def _polish_stopped(fine: LocalSolve, pair, limit_s) -> Outcome:
    return running.stopped(fine.structure.solver, fine.built.guess_vector(fine.problem, pair[0]), limit_s)


def _polish_one(fine: LocalSolve, source: LocalSolve, pair) -> Outcome:
    guess, outcome = pair
    from_guess = lambda: solve_starts(fine.built, fine.problem, [guess], fine.lbx, fine.ubx, 1, hold_first=fine.hold_first)[0]
    if outcome is None:
        return from_guess()
    problem = fine.problem
    duration = source.duration_of(outcome)
    x0 = fine._vector_of(source, outcome, guess)
    p = fine.built.pack(problem, guess.winding, duration if problem.duration.free else problem.duration.value)
    result = run(fine.built, p, fine.lbx, fine.ubx, x0)
    if result.status not in SUCCESS:
        # The coarse optimum did not carry over: the guess itself on the fine mesh.
        again = from_guess()
        again.solve_time_s += result.solve_time_s
        return again
    return result


def _coarse_structure(problem: Problem, fine: nlp.Structure) -> nlp.Structure:
    """The screening mesh: few intervals, explicit dynamics (fewest iterations),
    the screen's solver (:func:`armopt.search.screen_solver`; fatrop can spin
    past its iteration limit on wild starts, so the screen's workers are
    stopped at ``coarse_max_wall_s``), a loose tolerance
    and few iterations: the refinement on the problem's mesh does the polishing."""
    from dataclasses import replace

    return replace(
        fine,
        intervals=min(fine.intervals, search.coarse_intervals(problem)),
        dynamics="explicit",
        solver=search.screen_solver(problem),
        options=tuple(sorted(search.DEFAULTS.coarse_options(search.screen_solver(problem)).items())),
        jit=compiles(problem),  # the screen's hundreds of solves: 25% faster compiled
        expand=False,
    )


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
    what ran. The local mode tries ``starts`` guesses of the nearest class
    (default :func:`armopt.search.default_starts`).

    ``solver``: ``ipopt``, ``fatrop`` or ``auto`` (default: the problem's; see
    :func:`choose_solver`). ``workers``: processes for the starts (default: the
    cores). ``guess``: one explicit initial guess instead (a local solve).
    ``solver_options``: extra options for the solver itself (IPOPT's or fatrop's
    own). With fatrop, a start that fails is solved again with IPOPT, and
    ``plan.fallback`` says so. ``expand``: build the whole NLP in SX and let
    CasADi differentiate it. ``reuse``: this structure will be solved many
    times (``armopt batch`` says so), which lets ``auto`` pick fatrop.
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
    if mode not in search.MODES:
        raise ValueError(f"mode must be one of {search.MODES}, got {mode!r}")
    starts = r.starts if r.starts is not None else settings.starts
    seed = settings.seed if r.seed is None else r.seed
    budget = r.budget_s if r.budget_s is not None else (settings.budget_s or search.DEFAULTS.budget_s)
    options = tuple(sorted((r.solver_options or {}).items()))
    workers = r.workers if r.workers is not None else (os.cpu_count() or 1)
    if phases.active(problem):
        mode = "local"  # the search's coarse mesh would not keep the phases (docs/phases.md)
    reason = None if (r.guess is not None or mode == "local") else search.has_alternatives(problem)
    if reason is None:
        plan = _solve_local(problem, r.solver, starts if mode == "local" else None, workers, r.guess, options, r.warm_start, r.expand, r.reuse)
        plan.search = search.SearchReport(
            mode=mode if r.guess is None else "guess",
            reason=None if mode == "local" or r.guess is not None else "nothing to search: no other class or shape is competitive to follow (a guess-based judgement; docs/search.md, Known limits)",
            starts_run=len(plan.starts), converged=sum(s.status in SUCCESS for s in plan.starts),
            optima=[], coarse_intervals=plan.intervals, time_s=plan.solve_time_s, seed=seed,
        )
        return _refined(problem, plan)  # accuracy (issue 13): refine the plan's mesh to the tolerance
    plan, rivals = _solve_global(problem, r.solver, starts, workers, options, r.warm_start, r.expand, r.reuse, seed, budget, reason)
    return _refined_best(problem, plan, rivals, workers)


#: When refining the best optimum to the tolerance moves its cost by more than
#: this (relative), its mesh was too coarse to rank the optima: the rivals
#: within RIVALS_WITHIN of it (at most RIVALS) are refined too, and the cheapest
#: accurate plan wins; so it does when the best's refinement fails. Measured on
#: bench/global (swing-ups over 3 to 6 s): a 60-interval optimum 5% ahead can
#: end 10% behind once both are accurate.
RIVALS_MOVED, RIVALS_WITHIN, RIVALS = 1e-3, 0.3, 3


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
    """A rival's plan, and that plan refined to the tolerance (None if it did not converge)."""
    rival = make()
    return rival, (_refined(problem, rival) if rival.converged else None)


def _rank(outcome: Outcome) -> tuple:
    """Converged before not, then the cheaper first."""
    return (outcome.status not in SUCCESS, outcome.f if math.isfinite(outcome.f) else np.inf)


def _solve_global(problem, solver, starts, workers, options, warm_start, expand, reuse, seed, budget, reason) -> tuple[Plan, list]:
    """The global search's plan on the problem's mesh, and its rivals for
    :func:`_refined_best`: functions that make their plans, only if asked."""
    started = time.perf_counter()
    fine_solver = choose_solver(problem, solver, starts=1, reuse=reuse)
    fine = LocalSolve(problem, structure_of(problem, fine_solver, options, expand))
    coarse = LocalSolve(problem, _coarse_structure(problem, fine.structure), hold_first=False, bounded=True)
    rescue = None
    if coarse.structure.solver != "ipopt":  # the plain quintics fatrop misses, on IPOPT
        ipopt_options = tuple(sorted(search.DEFAULTS.coarse_options("ipopt").items()))
        rescue = LocalSolve(problem, replace(coarse.structure, solver="ipopt", options=ipopt_options), hold_first=False)
    report = search.global_search(problem, coarse, fine, starts, workers=workers, budget_s=budget, seed=seed, reason=reason, rescue=rescue)
    fallback = None
    if fine.structure.solver == "fatrop" and not any(o.status in SUCCESS for o in report.optima):
        # fatrop lost every refinement: IPOPT refines the same coarse optima.
        fallback = "fatrop did not converge; refined again with ipopt"
        fine = LocalSolve(problem, structure_of(problem, "ipopt", options, expand))
        report = search.global_search(problem, coarse, fine, starts, workers=workers, budget_s=budget, seed=seed, reason=reason, screened=report)
    candidates = [(o.outcome, o.guess) for o in report.optima]
    if warm_start is not None and warm_start.structure == fine.structure and warm_start.solution is not None:
        duration = float(warm_start.duration) if problem.duration.free else problem.duration.value
        warm_guess = Guess("warm start", duration, base_winding(problem))
        warm = run(fine.built, fine.built.pack(problem, warm_guess.winding, duration), fine.lbx, fine.ubx, warm_start.solution)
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
        outcome, chosen, margins, extra = _clear_best(fine.built, problem, ranked, fine.lbx, fine.ubx)
        fine.solve_time_s += extra
    build_time = fine.build_time_s + coarse.build_time_s + (rescue.build_time_s if rescue else 0.0)
    solve_time = fine.solve_time_s + coarse.solve_time_s + (rescue.solve_time_s if rescue else 0.0)
    plan = _plan(fine.built, problem, outcome, chosen, build_time, solve_time, starts_info, fallback)
    plan.obstacle_margins = None if margins is None else margins.tolist()
    _mark_collision(plan)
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
        rivals = [functools.partial(_plan, fine.built, problem, o, g, 0.0, o.solve_time_s, starts_info, fallback) for o, g in close]
    return plan, rivals


def _solve_local(problem, solver, starts, workers, guess, options, warm_start, expand, reuse) -> Plan:
    """The nearest class's few guesses (or one given guess), solved on the problem's mesh."""
    candidates = phases.candidate_guesses if phases.active(problem) else candidate_guesses
    guesses = [guess] if guess is not None else search.passable(problem, candidates(problem, starts), winding=lambda g: g.winding)
    solver = choose_solver(problem, solver, starts=len(guesses), reuse=reuse)
    local = LocalSolve(problem, structure_of(problem, solver, options, expand))
    built, lbx, ubx, build_time = local.built, local.lbx, local.ubx, local.build_time_s
    if warm_start is not None and warm_start.structure == built.structure and warm_start.solution is not None:
        # A neighbour's solution as the one initial guess; the default guesses if it fails.
        k0 = base_winding(problem)
        duration = problem.duration.value if not problem.duration.free else float(warm_start.duration)
        warm = run(built, built.pack(problem, k0, duration), lbx, ubx, warm_start.solution)
        if warm.status in SUCCESS:
            label = Guess("warm start", duration, k0)
            info = [StartOutcome(label.label, warm.status, warm.f, duration, warm.iterations, warm.solve_time_s)]
            return _mark_collision(_plan(built, problem, warm, label, build_time, warm.solve_time_s, info))
    outcomes = solve_starts(built, problem, guesses, lbx, ubx, min(workers, len(guesses)))

    fallback = None
    if built.structure.solver == "fatrop" and not any(o.status in SUCCESS for o in outcomes):
        ipopt = LocalSolve(problem, structure_of(problem, "ipopt", expand=expand))
        fallback = f"fatrop did not converge ({outcomes[0].message}); solved again with ipopt"
        outcomes = solve_starts(ipopt.built, problem, guesses, ipopt.lbx, ipopt.ubx, min(workers, len(guesses)))
        built, lbx, ubx = ipopt.built, ipopt.lbx, ipopt.ubx
        build_time += ipopt.build_time_s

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
        outcome, chosen, margins, extra = _clear_best(built, problem, ranked_pairs, lbx, ubx)
        solve_time += extra
    plan = _plan(built, problem, outcome, chosen, build_time, solve_time, starts_info, fallback)
    plan.obstacle_margins = None if margins is None else margins.tolist()
    return _mark_collision(plan)


# ---------------------------------------------------------------------- the plan
def _plan(built, problem, outcome, guess, build_time, solve_time, starts, fallback=None) -> Plan:
    x = outcome.x
    duration = built.duration(problem, x)
    p = built.pack(problem, guess.winding, duration)
    trajectory = built.trajectory(x, p, duration)
    N = built.structure.intervals
    t = trajectory.state_poly.breaks
    states = trajectory.state(t)
    tau = trajectory.torque(t)
    # The scheme's own quadrature of the effort, as in the objective.
    effort = float(built.effort(x, p))
    success = outcome.status in SUCCESS
    plan = Plan(
        problem=problem,
        status=outcome.status,
        success=success,
        message=outcome.message,
        cost=outcome.f,
        effort=float(effort),
        duration=duration,
        t=t,
        q=states[:, :2],
        qd=states[:, 2:],
        tau=tau,
        trajectory=trajectory,
        iterations=outcome.iterations,
        build_time_s=build_time,
        solve_time_s=solve_time,
        solver=built.structure.solver,
        method=built.structure.method,
        intervals=N,
        degree=built.structure.degree,
        starts=starts,
        best_start=guess.label,
        fallback=fallback,
        winding=tuple(int(v) for v in np.array(guess.turns) - np.array(base_winding(problem))),
        solution=x,
        structure=built.structure,
        solver_status=outcome.status,
    )
    if built.structure.phases:
        phases.finish(plan, built, x, p)
    if np.all(np.isfinite(x)):
        plan.audit = audit(problem, trajectory, _goal_state(problem, guess.winding))
        if built.structure.phases:
            phases.replay(plan)  # phase by phase
        plan.warnings = list(plan.audit.warnings)
        if success and plan.audit.verdict != "ok":
            plan.status, plan.success = plan.audit.verdict, False
            plan.message += f"; audit: {plan.audit.verdict}"
    return plan


def _mark_collision(plan: Plan) -> Plan:
    """A plan that collides between the points is not a success (issue 12's figure: -1e-4 m)."""
    if plan.success and plan.audit is not None and plan.audit.clearance < -CLEARANCE_TOLERANCE:
        plan.success, plan.status = False, "collision"
        plan.message += f"; collides between the points: clearance {plan.audit.contact.describe()}"
    return plan


def _clear_best(built, problem, ranked, lbx, ubx):
    """The best converged ``(outcome, guess)`` of ``ranked`` that clears every
    obstacle densely once inflated where it cuts in; else the best as it is.
    Returns the outcome, its guess, the margins (or None) and the extra solve time [s]."""
    extra_time = 0.0
    for outcome, guess in ranked:
        if outcome.status not in SUCCESS:
            break
        cleared, margins, extra = _clear_obstacles_densely(built, problem, guess, outcome, lbx, ubx)
        extra_time += extra
        if cleared.status in SUCCESS and _dense_clearance(built, problem, cleared, guess) >= -CLEARANCE_TOLERANCE:
            return cleared, guess, margins, extra_time
    return ranked[0][0], ranked[0][1], None, extra_time


def _dense_clearance(built, problem, outcome, guess) -> float:
    duration = built.duration(problem, outcome.x)
    trajectory = built.trajectory(outcome.x, built.pack(problem, guess.winding, duration), duration)
    return float(geometry.clearance(problem, trajectory.state(trajectory.sample(OBSTACLE_SAMPLES))[:, :2]).min())


def _clear_obstacles_densely(built, problem, guess, outcome, lbx, ubx, rounds: int = 6):
    """Keep-out holds at the collocation points; between them a link may cut a
    corner of an obstacle, or tunnel through a thin one. Measure each body's
    worst clearance from each obstacle along the interpolant (exact distances,
    :mod:`armopt.geometry`) and re-solve, warm-started, with that body's
    required clearance from that obstacle raised by more than the cut, until
    the path clears every obstacle densely. Returns the outcome, the margins
    (bodies, obstacles) [m] and the extra solve time; the audit says whether
    it cleared."""
    margins = np.zeros((nlp.bodies(built.structure), len(problem.obstacles)))
    extra_time = 0.0
    floor = 1e-6 * sum(problem.arm.lengths)
    for _ in range(rounds):
        duration = built.duration(problem, outcome.x)
        p = built.pack(problem, guess.winding, duration, margins)
        trajectory = built.trajectory(outcome.x, p, duration)
        q = trajectory.state(trajectory.sample(OBSTACLE_SAMPLES))[:, :2]
        cuts = -geometry.clearances(problem, q).min(axis=0)  # (bodies, obstacles), > 0: inside
        # Cuts within half the audit's tolerance stand: chasing them would only
        # make the result depend on the last digits of the solution.
        deep = cuts > CLEARANCE_TOLERANCE / 2
        if not np.any(deep):
            break
        margins = margins + np.where(deep, 1.5 * cuts + floor, 0.0)
        p = built.pack(problem, guess.winding, duration, margins)
        refined = run(built, p, lbx, ubx, outcome.x)
        extra_time += refined.solve_time_s
        if refined.status not in SUCCESS:
            break
        outcome = refined
    return outcome, margins, extra_time


def _refined(problem: Problem, plan: Plan) -> Plan:
    """The plan on a mesh refined to meet ``transcription.tolerance`` (see :mod:`armopt.refine`)."""
    from .refine import refine

    if not problem.transcription.refine:
        return plan
    return phases.refine(problem, plan) if phases.active(problem) else refine(problem, plan)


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
