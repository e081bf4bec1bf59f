"""Planning: from a :class:`Problem` to a :class:`Plan`, audited.

``solve(problem)`` builds (or reuses) the NLP of the problem's structure, fills
in its data, solves from one or several initial guesses, and audits the best
solution: the dynamics defect and the constraints densely between the nodes,
and an open-loop replay of the torques through an accurate integrator.
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
import multiprocessing

import numpy as np

from . import dynamics, nlp
from .audit import Audit, audit
from .errors import ArmoptError, ProblemError
from .problem import Problem
from .search import Guess, _goal_state, base_winding, candidate_guesses, guess_motion
from .trajectory import PiecewisePolynomial, Trajectory

IPOPT_STATUS = {
    "Solve_Succeeded": "optimal",
    "Solved_To_Acceptable_Level": "acceptable",
    "Infeasible_Problem_Detected": "infeasible",
    "Maximum_Iterations_Exceeded": "max-iterations",
    "Maximum_CpuTime_Exceeded": "time-limit",
    "Maximum_WallTime_Exceeded": "time-limit",
    "Restoration_Failed": "restoration-failed",
    "Search_Direction_Becomes_Too_Small": "step-too-small",
    "Diverging_Iterates": "diverging",
    "Invalid_Number_Detected": "invalid-number",
    "Not_Enough_Degrees_Of_Freedom": "too-few-degrees-of-freedom",
    "User_Requested_Stop": "stopped",
    "Error_In_Step_Computation": "step-failed",
}
UNIFIED_STATUS = {
    "SOLVER_RET_SUCCESS": "optimal",
    "SOLVER_RET_LIMITED": "max-iterations",
    "SOLVER_RET_INFEASIBLE": "infeasible",
    "SOLVER_RET_NAN": "invalid-number",
}
SUCCESS = ("optimal", "acceptable")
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
    winding: int = 0
    #: how much the obstacles were inflated [m] to clear them between the nodes
    obstacle_margins: list | None = None
    #: the NLP's solution vector and the structure it belongs to (for warm starts)
    solution: np.ndarray | None = None
    structure: object = None
    #: the solver's own status (``status`` may be the audit's verdict instead)
    solver_status: str = ""
    #: what the audit found wrong, one line each (empty when the plan is sound)
    warnings: list = field(default_factory=list)
    #: how the mesh was refined (see :mod:`armopt.refine`), or None
    refinement: dict | None = None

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


def mesh_of(problem: Problem) -> np.ndarray:
    """The problem's mesh: each interval's fraction of the duration, shape (N,),
    summing to 1 (uniform unless :func:`armopt.refine.refine` moved its points)."""
    tr = problem.transcription
    if tr.mesh is not None:
        return np.asarray(tr.mesh, dtype=float)
    return np.full(tr.intervals, 1.0 / tr.intervals)


def node_fractions(mesh: np.ndarray) -> np.ndarray:
    """The nodes' times as fractions of the duration, shape (N + 1,), from 0 to 1."""
    breaks = np.concatenate([[0.0], np.cumsum(mesh)])
    breaks[-1] = 1.0
    return breaks


def _initial_vector(built: nlp.Built, problem: Problem, guess: Guess) -> np.ndarray:
    """The guess on the NLP's blocks; torques by inverse dynamics along it, so the
    guess satisfies the dynamics and only the cost is left to improve."""
    arm = problem.arm
    S_inv = np.linalg.inv(arm.actuation_matrix)

    def motion(t):
        q, qd, qdd = guess_motion(problem, guess, t)
        return q, qd, qdd, _inverse_dynamics(arm, q, qd, qdd) @ S_inv.T

    return vector_of_motion(built, problem, motion, guess.duration)


def vector_of_motion(built: nlp.Built, problem: Problem, motion, duration: float) -> np.ndarray:
    """The NLP's vector sampled from ``motion(t) -> (q, qd, qdd, tau)`` (each (n, 2))
    at every block's time on the problem's mesh; ``duration`` [s]."""
    N = built.structure.intervals
    T = duration
    x0 = np.zeros(built.nx)
    mesh = mesh_of(problem)
    starts = node_fractions(mesh)[:-1]
    blocks = [(c, built.index[name], starts, mesh) for name, c in built.components.items()]
    blocks += [(built.components[name], idx[None, :], np.array([1.0]), np.zeros(1)) for name, idx in built.last.items()]
    for component, idx, t_nodes, h in blocks:
        t = np.minimum(t_nodes + component.offset * h, 1.0) * T
        if component.kind == "duration":
            x0[idx] = T
            continue
        q, qd, qdd, tau = motion(t)
        if component.kind == "state":
            x0[idx] = np.hstack([q, qd])
        elif component.kind == "accel":
            x0[idx] = qdd
        elif component.kind == "torque":
            x0[idx] = tau
    return x0


def _inverse_dynamics(arm, q, qd, qdd) -> np.ndarray:
    """Generalized forces along a sampled motion: (n, 2) arrays in, (n, 2) out."""
    return np.asarray(dynamics.generalized_forces(q.T, qd.T, qdd.T, arm.parameters)).T


# ---------------------------------------------------------------------- structure and data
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
    if choice != "auto":
        return choice
    fits = problem.transcription.intervals <= FATROP_MAX_INTERVALS and not problem.duration.free
    return "fatrop" if fits and (starts > 1 or reuse) else "ipopt"


def structure_of(problem: Problem, solver: str | None = None, options: tuple = (), expand: bool = False) -> nlp.Structure:
    tr = problem.transcription
    return nlp.Structure(
        method=tr.method,
        intervals=tr.intervals,
        degree=tr.degree if tr.method == "radau" else None,
        actuation=problem.arm.actuation,
        free_duration=problem.duration.free,
        obstacles=len(problem.obstacles),
        elbow_limits=problem.limits.elbow is not None,
        torque_limits=problem.limits.torque is not None,
        velocity_limits=problem.limits.velocity is not None,
        solver=solver or choose_solver(problem),
        options=options,
        expand=expand,
        dynamics=tr.dynamics,
        jit=tr.jit,
    )


def _parameters(built: nlp.Built, problem: Problem, winding: int, duration: float, margins=None) -> np.ndarray:
    """The NLP's data. ``margins`` [m] inflate the obstacles' radii (see :func:`solve`)."""
    margins = np.zeros(len(problem.obstacles)) if margins is None else margins
    obstacles = [v for o, m in zip(problem.obstacles, margins) for v in (*o.center, o.radius + m)]
    return built.parameters.pack(
        arm=problem.arm.parameters,
        start=problem.start.state,
        goal=_goal_state(problem, winding),
        duration=duration,
        effort_weight=problem.cost.effort,
        time_weight=problem.cost.time,
        elbow=problem.limits.elbow if problem.limits.elbow is not None else (0.0, 0.0),
        torque_limit=problem.limits.torque if problem.limits.torque is not None else (0.0, 0.0),
        velocity_limit=problem.limits.velocity if problem.limits.velocity is not None else (0.0, 0.0),
        obstacles=obstacles,
        mesh=mesh_of(problem),
    )


def _bounds(built: nlp.Built, problem: Problem) -> tuple[np.ndarray, np.ndarray]:
    lbx, ubx = np.full(built.nx, -np.inf), np.full(built.nx, np.inf)
    limits = problem.limits
    blocks = [(c, built.index[name]) for name, c in built.components.items()] + [
        (built.components[name], idx[None, :]) for name, idx in built.last.items()
    ]
    for component, idx in blocks:
        if component.copy:
            continue  # bounded where it lives, in the next stage
        if component.kind == "state" and limits.velocity is not None:
            v = np.array(limits.velocity)
            lbx[idx[:, 2:]], ubx[idx[:, 2:]] = -v, v
        elif component.kind == "torque" and limits.torque is not None:
            tau = np.array(limits.torque)
            lbx[idx], ubx[idx] = -tau, tau
        elif component.kind == "duration":
            lbx[idx], ubx[idx] = problem.duration.min, problem.duration.max
    for endpoint, at_start in ((problem.start, True), (problem.goal, False)):
        if endpoint.hold:
            idx, value = _hold(built, problem, endpoint, at_start)
            lbx[idx], ubx[idx] = value, value
    return lbx, ubx


def _hold(built: nlp.Built, problem: Problem, endpoint, at_start: bool):
    """Where and to what an end's hold fixes the NLP: at rest there (the end
    state's velocity is zero), zero acceleration makes the torque the holding
    torque ``S^-1 G(q)``. With accelerations as variables, the acceleration at
    the end is fixed at 0 and the dynamics rows give the torque; with them
    substituted (explicit), the torque is fixed at the holding torque."""
    explicit = built.structure.dynamics == "explicit"
    if built.structure.method == "radau":  # the last Radau point is the end; none is the start
        d = built.structure.degree
        idx = built.index[f"U{d}" if explicit else f"A{d}"][-1]
    elif at_start:
        idx = built.index["u" if explicit else "a"][0]
    else:
        idx = built.last["u" if explicit else "a"]
    value = problem.arm.gravity_torques(endpoint.q) if explicit else np.zeros(2)
    return idx, value


# ---------------------------------------------------------------------- solving
@dataclass
class _Outcome:
    x: np.ndarray
    f: float
    status: str
    message: str
    iterations: int
    solve_time_s: float


def _status(solver_name: str, stats: dict) -> tuple[str, str]:
    raw = str(stats.get("return_status", ""))
    if solver_name == "ipopt":
        status = IPOPT_STATUS.get(raw, "error")
    else:
        status = UNIFIED_STATUS.get(str(stats.get("unified_return_status", "")), "error")
        if status == "error" and stats.get("success"):
            status = "optimal"
    if solver_name != "ipopt":  # fatrop's own code is a bare integer: say it in words too
        raw = f"{stats.get('unified_return_status', '')} (return code {raw})"
    return status, f"{solver_name}: {raw}"


def _run(built: nlp.Built, p, lbx, ubx, x0) -> _Outcome:
    started = time.perf_counter()
    try:
        solution = built.solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=built.lbg, ubg=built.ubg)
    except RuntimeError as error:  # a solver that throws (e.g. NaN in a function) returns its guess
        return _Outcome(np.asarray(x0), float("nan"), "error", f"{built.structure.solver}: {error}".splitlines()[0], 0, time.perf_counter() - started)
    elapsed = time.perf_counter() - started
    stats = built.solver.stats()
    status, message = _status(built.structure.solver, stats)
    x = np.asarray(solution["x"]).ravel()
    f = float(solution["f"])
    if not np.all(np.isfinite(x)) or not math.isfinite(f):
        status, message = "invalid-number", message + " (non-finite iterate)"
    return _Outcome(x, f, status, message, int(stats.get("iter_count", 0)), elapsed)


def _run_start(built: nlp.Built, p, lbx, ubx, x0, fixed_duration: float | None) -> _Outcome:
    """One start. With a free duration, first solve with the duration held at
    the guess, then free it from there: the fixed-duration problem is far better
    behaved, and its optimum is a much better guess than a quintic."""
    if fixed_duration is None or built.structure.solver == "fatrop":
        # fatrop's interior point takes ~1000 iterations on a duration held by
        # equal bounds (measured on problems/free_duration.yaml); it goes free at once.
        return _run(built, p, lbx, ubx, x0)
    T = built.last["T"]
    held_lbx, held_ubx = lbx.copy(), ubx.copy()
    every_T = np.concatenate([built.index["T"].ravel(), T])
    held_lbx[every_T] = held_ubx[every_T] = fixed_duration
    first = _run(built, p, held_lbx, held_ubx, x0)
    second = _run(built, p, lbx, ubx, first.x if first.status in SUCCESS else x0)
    second.iterations += first.iterations
    second.solve_time_s += first.solve_time_s
    return second


def _worker_run(args):
    structure, *rest = args
    return _run_start(nlp.build(structure), *rest)


def _solve_starts(built, problem, guesses, lbx, ubx, workers, margins=None):
    jobs = []
    for guess in guesses:
        duration = guess.duration if problem.duration.free else problem.duration.value
        p = _parameters(built, problem, guess.winding, duration, margins)
        held = guess.duration if problem.duration.free else None
        jobs.append((built.structure, p, lbx, ubx, _initial_vector(built, problem, guess), held))
    if workers > 1 and len(jobs) > 1 and "fork" in multiprocessing.get_all_start_methods():
        # Forked workers inherit the built solver: no construction in them.
        with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=multiprocessing.get_context("fork")) as pool:
            return list(pool.map(_worker_run, jobs))
    return [_run_start(built, *job[1:]) for job in jobs]


def _trajectory(built: nlp.Built, x: np.ndarray, p: np.ndarray, duration: float) -> Trajectory:
    """The scheme's own polynomials, evaluated from the same symbolic coefficients the NLP uses."""
    N = built.structure.intervals
    V = x[: built.n_stage * N].reshape(N, built.n_stage).T
    S_next = np.hstack([V[: built.n_state, 1:], x[built.n_stage * N :, None]])
    x_coeffs, u_coeffs = (np.asarray(c) for c in built.coefficients(V[: built.n_state], V[built.n_state :], S_next, p))
    x_coeffs = x_coeffs.reshape(4, N, -1).transpose(1, 2, 0)
    u_coeffs = u_coeffs.reshape(2, N, -1).transpose(1, 2, 0)
    breaks = duration * node_fractions(built.parameters.mesh(p))
    return Trajectory(PiecewisePolynomial(breaks, x_coeffs), PiecewisePolynomial(breaks, u_coeffs))


def _duration(built: nlp.Built, problem: Problem, x: np.ndarray) -> float:
    """The plan's duration [s]: the problem's, or the solution's when free."""
    return float(x[built.last["T"]][0]) if problem.duration.free else float(problem.duration.value)


def _plan(built, problem, outcome, guess, build_time, solve_time, starts, fallback=None) -> Plan:
    x = outcome.x
    duration = _duration(built, problem, x)
    p = _parameters(built, problem, guess.winding, duration)
    trajectory = _trajectory(built, x, p, duration)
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
        winding=guess.winding - base_winding(problem),
        solution=x,
        structure=built.structure,
        solver_status=outcome.status,
    )
    if np.all(np.isfinite(x)):
        plan.audit = audit(problem, trajectory, _goal_state(problem, guess.winding))
        plan.warnings = list(plan.audit.warnings)
        if success and plan.audit.verdict != "ok":
            plan.status, plan.success = plan.audit.verdict, False
            plan.message += f"; audit: {plan.audit.verdict}"
    return plan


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
) -> Plan:
    """Plan ``problem``; returns a :class:`Plan` (never raises for a failed solve).

    ``solver``: ``ipopt``, ``fatrop`` or ``auto`` (default: the problem's; see
    :func:`choose_solver`). ``starts``: how
    many initial guesses to try (default :func:`armopt.search.default_starts`); the best
    converged one is kept and all are listed in ``plan.starts``. ``workers``:
    processes for the starts (default: the cores, at most the starts).
    ``guess``: one explicit initial guess instead. ``solver_options``: extra
    options for the solver itself (IPOPT's or fatrop's own). With fatrop, a
    start that fails is solved again with IPOPT, and ``plan.fallback`` says so.
    ``expand``: build the whole NLP in SX and let CasADi differentiate it (about
    5x slower to build, about as fast to solve). ``reuse``: this structure will be
    solved many times (``armopt batch`` says so), which lets ``auto`` pick fatrop.
    ``warm_start``: a plan of a neighbouring problem of the same structure whose
    solution is tried first (fixed-duration or free); if it does not converge,
    the default guesses run.
    """
    options = tuple(sorted((solver_options or {}).items()))
    guesses = [guess] if guess is not None else candidate_guesses(problem, starts)
    solver = choose_solver(problem, solver, starts=len(guesses), reuse=reuse)
    structure = structure_of(problem, solver, options, expand)
    cached = nlp.build.cache_info().currsize
    try:
        built = nlp.build(structure)
    except ArmoptError as error:  # e.g. jit without a compiler: say which problem asked
        raise ProblemError(f"{problem.source or problem.name}: {error}") from None
    build_time = built.build_time_s if nlp.build.cache_info().currsize > cached else 0.0
    lbx, ubx = _bounds(built, problem)
    if warm_start is not None and warm_start.structure == built.structure and warm_start.solution is not None:
        # A neighbour's solution as the one initial guess; the default guesses if it fails.
        k0 = base_winding(problem)
        duration = problem.duration.value if not problem.duration.free else float(warm_start.duration)
        warm = _run(built, _parameters(built, problem, k0, duration), lbx, ubx, warm_start.solution)
        if warm.status in SUCCESS:
            label = Guess("warm start", duration, k0)
            info = [StartOutcome(label.label, warm.status, warm.f, duration, warm.iterations, warm.solve_time_s)]
            return _refined(problem, _plan(built, problem, warm, label, build_time, warm.solve_time_s, info))
    if workers is None:
        workers = min(len(guesses), os.cpu_count() or 1)
    outcomes = _solve_starts(built, problem, guesses, lbx, ubx, workers)

    fallback = None
    if structure.solver == "fatrop" and not any(o.status in SUCCESS for o in outcomes):
        ipopt_structure = structure_of(problem, "ipopt", expand=expand)
        ipopt_built = nlp.build(ipopt_structure)
        ipopt_lbx, ipopt_ubx = _bounds(ipopt_built, problem)
        fallback = f"fatrop did not converge ({outcomes[0].message}); solved again with ipopt"
        outcomes = _solve_starts(ipopt_built, problem, guesses, ipopt_lbx, ipopt_ubx, workers)
        built = ipopt_built

    starts_info = []
    for g, o in zip(guesses, outcomes):
        starts_info.append(StartOutcome(g.label, o.status, o.f, _duration(built, problem, o.x), o.iterations, o.solve_time_s))
    ranked = sorted(
        range(len(outcomes)),
        key=lambda i: (outcomes[i].status not in SUCCESS, outcomes[i].f if math.isfinite(outcomes[i].f) else np.inf),
    )
    best = ranked[0]
    outcome, chosen = outcomes[best], guesses[best]
    solve_time = sum(o.solve_time_s for o in outcomes)
    margins = None
    if problem.obstacles and outcome.status in SUCCESS:
        outcome, margins, extra = _clear_obstacles_densely(built, problem, chosen, outcome, lbx, ubx)
        solve_time += extra
    plan = _plan(built, problem, outcome, chosen, build_time, solve_time, starts_info, fallback)
    plan.obstacle_margins = None if margins is None else [float(m) for m in margins]
    return _refined(problem, plan)  # accuracy (issue 13): the lead moves this call after the search


def _refined(problem: Problem, plan: Plan) -> Plan:
    """The plan on a mesh refined to meet ``transcription.tolerance`` (see :mod:`armopt.refine`)."""
    from .refine import refine

    return refine(problem, plan) if problem.transcription.refine else plan


def _clear_obstacles_densely(built, problem, guess, outcome, lbx, ubx, rounds: int = 6):
    """Keep-out holds at the collocation points; between them the path may cut
    a corner. Measure the worst cut of each obstacle along the interpolant and
    re-solve, warm-started, with that obstacle's radius inflated by more than
    the cut, until the path clears every obstacle densely."""
    margins = np.zeros(len(problem.obstacles))
    extra_time = 0.0
    for _ in range(rounds):
        duration = _duration(built, problem, outcome.x)
        p = _parameters(built, problem, guess.winding, duration, margins)
        trajectory = _trajectory(built, outcome.x, p, duration)
        q = trajectory.state(trajectory.sample(20))[:, :2]
        tip = problem.arm.fk_many(q[:, :2])
        cuts = np.array([o.radius - np.hypot(*(tip - o.center).T).min() for o in problem.obstacles])
        if np.all(cuts <= 0):
            break
        margins = margins + np.where(cuts > 0, 1.5 * cuts + 1e-6 * sum(problem.arm.lengths), 0.0)
        p = _parameters(built, problem, guess.winding, duration, margins)
        refined = _run(built, p, lbx, ubx, outcome.x)
        extra_time += refined.solve_time_s
        if refined.status not in SUCCESS:
            break
        outcome = refined
    return outcome, margins, extra_time
