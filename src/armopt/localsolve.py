"""One local solve: the problem's NLP structure (:func:`structure_of`, the
solver :func:`choose_solver` picks, the compiled functions :func:`compiles`
asks for) and :class:`LocalSolve`, which solves it from guesses or from
another structure's solution (the search's polish). The screen's coarse
structure is :func:`coarse_structure`.
"""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np

from . import compiled, nlp, phases
from . import run as running
from . import search, searchspace
from .errors import ArmoptError, ProblemError
from .problem import Problem
from .run import SUCCESS, Outcome, run, solve_starts
from .searchspace import Guess
from .trajectory import Trajectory
from .workers import fork_map


#: Above this many intervals IPOPT's iterations win (measured: N = 200 and 400).
FATROP_MAX_INTERVALS = 100


def choose_solver(problem: Problem, solver: str | None = None, starts: int = 1, reuse: bool = False) -> str:
    """The solver for ``problem``: an explicit choice, else the problem's, else ``auto``.

    ``auto`` picks fatrop where it is faster end to end, as measured by
    ``armopt bench``: up to ``FATROP_MAX_INTERVALS`` intervals, when its longer
    construction (at N = 50 about 55 to 65 ms against IPOPT's 35 to 40, at
    N = 100 about 110 against 50) is repaid, that is, for several starts or a structure
    solved again and again (``reuse``: a batch says so, and so can a caller
    solving it in a loop; measured on the basic reach, 6.7 against 8.0 ms a
    call). A single one-off solve goes to IPOPT. So do free-duration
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


def compressed(problem: Problem, jit: bool, searching: bool = False) -> bool:
    """Whether Hermite-Simpson's midpoint states are expressions (``transcription.form``).

    ``auto`` takes the compressed form for a local solve whose stage functions
    are compiled (``jit``, and not expanded: CasADi then differentiates the
    whole NLP): the same NLP in fewer variables and rows, a denser
    Hessian. Compiled, IPOPT's solve of the basic reach is 0.78x to 0.79x the
    separated form's at N = 50 and 200 (the same iterations and optimum; over
    400 goals of the basic arm the same plan on 394, cheaper on 5, dearer on
    1); interpreted it is 1.33x to 1.37x, expanded 1.46x to 1.62x. The global
    search (``searching``) and via points or goal sequences keep the separated
    form their starts were tuned on: from the same start the solver can end in
    another optimum (from 700 turned guesses, 469 the same, 116 cheaper, 115
    dearer), and in the compressed form the search lost free_duration_example's
    best (21.01 against 20.26) and the pick-and-place cycle its cheaper swing
    (460.5 against 352.2)."""
    tr = problem.transcription
    if tr.method != "hermite-simpson":
        return False  # the other schemes have no such form: one structure, one cache entry
    if tr.form == "auto":
        return jit and not searching and not phases.active(problem)
    return tr.form == "compressed"


def structure_of(problem: Problem, solver: str | None = None, options: tuple = (), expand: bool = False,
                 searching: bool = False) -> nlp.Structure:
    """The NLP structure of ``problem``'s own mesh; ``searching``: for the global search (:func:`compressed`)."""
    tr = problem.transcription
    differentiates = expand or phases.active(problem)  # CasADi differentiates the whole NLP
    jit = compiles(problem, differentiates)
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
        compressed=compressed(problem, jit and not differentiates, searching),
        jit=jit,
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


def built_for(structure: nlp.Structure, problem: Problem) -> tuple[nlp.Built, float]:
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
        self.built, self.build_time_s = built_for(structure, problem)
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
        capped = LocalSolve(self.problem, capped_structure(self.structure, POLISH_MAX_ITER, POLISH_MAX_WALL_S), self.hold_first)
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


def capped_structure(structure: nlp.Structure, max_iter: int | None = None, max_wall_time: float | None = None) -> nlp.Structure:
    """``structure`` with its solver's iterations and wall time [s] at most these
    (its own where lower; None: as they are). The layout is the same."""
    if max_iter is None and max_wall_time is None:
        return structure
    options = dict(structure.options)
    for key, limit, kind in (("max_iter", max_iter, int), ("max_wall_time", max_wall_time, float)):
        if limit is not None:
            options[key] = min(kind(options.get(key, limit)), kind(limit))
    return replace(structure, options=tuple(sorted(options.items())))


def coarse_structure(problem: Problem, fine: nlp.Structure) -> nlp.Structure:
    """The screening mesh: few intervals, explicit dynamics (fewest iterations),
    the screen's solver (:func:`armopt.search.screen_solver`; fatrop can spin
    past its iteration limit on wild starts, so the screen's workers are
    stopped at ``coarse_max_wall_s``), a loose tolerance
    and few iterations: the refinement on the problem's mesh does the polishing.
    Hermite-Simpson in ``fine``'s form: separated by default (:func:`compressed`;
    compressed, 148 of swingup_serial_free's 196 starts converged against 157,
    and the bench lost three problems' best)."""
    return replace(
        fine,
        intervals=min(fine.intervals, search.coarse_intervals(problem)),
        dynamics="explicit",
        solver=search.screen_solver(problem),
        options=tuple(sorted(searchspace.DEFAULTS.coarse_options(search.screen_solver(problem)).items())),
        jit=compiles(problem),  # the screen's hundreds of solves: 25% faster compiled
        expand=False,
    )
