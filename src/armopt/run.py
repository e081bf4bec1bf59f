"""Running the solver: one solve of a built NLP, one start, many starts.

:func:`run` solves a built NLP (:class:`armopt.nlp.Built`) once from a given
vector and returns an :class:`Outcome` with the solver's status in armopt's
words; fatrop runs in a forked server process, kept for the next solve of the
same NLP and killed at a solve's wall-time limit. :func:`run_start` is one
start of a local solve (a free duration held first), :func:`solve_starts` many
starts, in forked worker processes where there are several.
"""

from __future__ import annotations

import math
import os
import re
import time
from dataclasses import dataclass

import numpy as np

from . import nlp, phases
from . import workers as _workers
from .workers import fork_map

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
#: fatrop's own outcome, ``stats["fatrop"]["return_flag"]`` (its
#: ``IpSolverReturnFlag``, casadi/include/fatrop/ip_algorithm/ip_algorithm.hpp):
#: its return code, and CasADi's unified status, say only success (0, and
#: ``SOLVER_RET_SUCCESS``) or not (1, ``SOLVER_RET_UNKNOWN``). Measured: the
#: iteration limit is flag 1 (``max_iter`` 3 on heavy_torque_free), an
#: infeasible torque limit flag 4. An acceptable point (flag 2) meets only
#: fatrop's acceptable tolerance and is not counted as converged: the planner
#: then solves again with IPOPT, which reaches the tolerance asked for (measured:
#: tests/test_collision.py's Radau case at N = 16 stops at a dual infeasibility
#: of 6e-7, its cost 7e-8 off IPOPT's).
FATROP_FLAGS = {
    0: ("Success", "optimal"),
    1: ("MaxIterExceeded", "max-iterations"),
    2: ("StopAtAcceptablePoint", "acceptable-point"),
    3: ("LocalInfeasibility", "infeasible"),
    4: ("LineSearchFailed", "line-search-failed"),
    5: ("ErrorInStepComputation", "step-failed"),
    6: ("Unknown", "error"),
}
SUCCESS = ("optimal", "acceptable")


@dataclass
class Outcome:
    """One solve: the solution vector (or the last iterate), the objective, the
    status in armopt's words (:data:`SUCCESS` when converged) and the solver's."""

    x: np.ndarray
    f: float
    status: str
    message: str
    iterations: int
    solve_time_s: float


def status_of(solver_name: str, stats: dict) -> tuple[str, str]:
    """The solver's statistics as armopt's status and a message in the solver's words."""
    raw = str(stats.get("return_status", ""))
    if solver_name == "ipopt":
        status = IPOPT_STATUS.get(raw, "error")
        return status, f"{solver_name}: {raw}"
    flag = (stats.get("fatrop") or {}).get("return_flag")
    if flag in FATROP_FLAGS:
        name, status = FATROP_FLAGS[flag]
        return status, f"{solver_name}: {name} (return flag {flag})"
    status = UNIFIED_STATUS.get(str(stats.get("unified_return_status", "")), "error")
    if status == "error" and stats.get("success"):
        status = "optimal"
    return status, f"{solver_name}: {stats.get('unified_return_status', '')} (return code {raw})"


#: Run each fatrop solve in a forked process killed at its wall-time limit
#: (:func:`wall_limit`: ``max_wall_time``, else ``nlp.MAX_WALL_TIME_S``; see
#: :class:`_Server`), unless this process is itself killed at a limit
#: (:data:`armopt.workers.BOUND_S`: a worker of the start pool or of a batch).
#: Benchmarks turn it off to time fatrop's solve alone.
FATROP_IN_CHILD = True
#: fatrop servers kept at once (one per built NLP, the least recently used stopped)
MAX_SERVERS = 4


def run(built: nlp.Built, p, lbx, ubx, x0) -> Outcome:
    """Solve ``built`` once with data ``p`` and bounds from ``x0``."""
    if built.structure.solver == "fatrop" and FATROP_IN_CHILD and _workers.BOUND_S is None and hasattr(os, "fork"):
        return run_in_child(built, p, lbx, ubx, x0, wall_limit(built.structure))
    return run_here(built, p, lbx, ubx, x0)


def stopped(solver: str, x0, limit_s: float | None, elapsed_s: float | None = None) -> Outcome:
    """The outcome of a solve stopped at its wall-time limit ``limit_s`` [s]
    (``time-limit``), or whose process ended without an answer (``None``: ``error``)."""
    said = f"stopped after {limit_s:g} s (its wall-time limit)" if limit_s is not None else "the solve's process ended without an answer"
    return Outcome(np.asarray(x0), float("nan"), "time-limit" if limit_s is not None else "error", f"{solver}: {said}", 0,
                   elapsed_s if elapsed_s is not None else (limit_s or 0.0))


class _Server:
    """A forked process that keeps one built NLP (inherited: nothing is built or
    pickled but the data) and solves it on request, so that a fatrop solve is
    bounded in time without a fork per solve (5 to 50 ms each). The parent
    kills it at a solve's limit; it dies with the parent, and ends when its
    job pipe closes."""

    def __init__(self, built: nlp.Built):
        self.built = built  # kept: the server's key is id(built)
        self.pid, self.jobs, self.results = _workers.start_server(self._serve)

    def _serve(self, jobs: int, results: int) -> None:
        while True:
            try:
                p, lbx, ubx, x0 = _workers.receive(jobs)
            except EOFError:  # the parent closed the pipe, or ended
                return
            _workers.send(results, run_here(self.built, p, lbx, ubx, x0))

    def solve(self, p, lbx, ubx, x0, limit_s: float) -> tuple[str, Outcome | None]:
        """``("ok", outcome)``; ``("limit", None)`` past ``limit_s`` [s]; ``("died", None)``
        if the server ended without an answer (a crash in the solver)."""
        import select

        try:
            _workers.send(self.jobs, (p, lbx, ubx, x0))
        except OSError:
            return "died", None
        reply, deadline = _workers.Reply(), time.monotonic() + limit_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not select.select([self.results], [], [], remaining)[0]:
                return "limit", None
            try:
                whole, outcome = reply.read(self.results)
            except EOFError:
                return "died", None
            if whole:
                return "ok", outcome

    def stop(self) -> None:
        _workers.end_process(self.pid, (self.jobs, self.results), kill=True)


#: this process's fatrop servers, by id of their built NLP, the most recently used last
_SERVERS: dict = {}
if hasattr(os, "register_at_fork"):  # a forked process starts its own: the inherited ones are its parent's
    os.register_at_fork(after_in_child=_SERVERS.clear)


def _server(built: nlp.Built) -> _Server:
    server = _SERVERS.pop(id(built), None)
    if server is None or server.built is not built:
        server = _Server(built)
    _SERVERS[id(built)] = server
    while len(_SERVERS) > MAX_SERVERS:
        _SERVERS.pop(next(iter(_SERVERS))).stop()
    return server


def _forget(built: nlp.Built) -> None:
    server = _SERVERS.pop(id(built), None)
    if server is not None:
        server.stop()


def run_in_child(built: nlp.Built, p, lbx, ubx, x0, limit_s: float) -> Outcome:
    """fatrop has no wall-time limit and can spin past its iteration limit
    (measured: a goal given in degrees, still running after 300 s). So it runs
    in a forked process of its own (:class:`_Server`, kept for the next solve
    of the same NLP) that is killed at ``limit_s``; the outcome then says
    ``time-limit`` and the caller falls back on IPOPT as for any failed fatrop
    solve."""
    started = time.perf_counter()
    said, outcome = _server(built).solve(p, lbx, ubx, x0, limit_s)
    if said != "ok":
        _forget(built)  # killed, or dead: the next solve gets a new one
        return stopped("fatrop", x0, limit_s if said == "limit" else None, time.perf_counter() - started)
    return outcome


def run_here(built: nlp.Built, p, lbx, ubx, x0) -> Outcome:
    started = time.perf_counter()
    try:
        solution = built.solve_call.call(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=built.lbg, ubg=built.ubg)
    except RuntimeError as error:  # a solver that throws (e.g. NaN in a function) returns its guess
        return Outcome(np.asarray(x0), float("nan"), "error", f"{built.structure.solver}: {_reason(error)}", 0, time.perf_counter() - started)
    elapsed = time.perf_counter() - started
    stats = built.solve_call.stats()
    status, message = status_of(built.structure.solver, stats)
    x = solution["x"].ravel()
    f = float(solution["f"][0, 0])
    if not np.all(np.isfinite(x)) or not math.isfinite(f):
        status, message = "invalid-number", message + " (non-finite iterate)"
    return Outcome(x, f, status, message, int(stats.get("iter_count", 0)), elapsed)


def _reason(error: Exception) -> str:
    """What a CasADi error says, without its call chain: its last line (the first
    ones only name the functions it passed through, ``Error in Function::call for
    'armopt' [FatropInterface] at .../function.cpp:1655:``), without the C++
    source location it starts with."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    return re.sub(r"^\S*\.(?:cpp|hpp|h):\d+:\s*", "", lines[-1]) if lines else error.__class__.__name__


def run_start(built: nlp.Built, p, lbx, ubx, x0, fixed_duration: float | None) -> Outcome:
    """One start. With a free duration, first solve with the duration held at
    the guess, then free it from there: the fixed-duration problem is far better
    behaved, and its optimum is a much better guess than a quintic."""
    if fixed_duration is None or built.structure.solver == "fatrop":
        # fatrop's interior point takes ~1000 iterations on a duration held by
        # equal bounds (measured on problems/free_duration.yaml); it goes free at once.
        return run(built, p, lbx, ubx, x0)
    T = built.last["T"]
    held_lbx, held_ubx = lbx.copy(), ubx.copy()
    every_T = np.concatenate([built.index["T"].ravel(), T])
    # with phases, each phase's duration is held at its own guess
    held_lbx[every_T] = held_ubx[every_T] = phases.held_durations(built, x0) if built.structure.phases else fixed_duration
    first = run(built, p, held_lbx, held_ubx, x0)
    second = run(built, p, lbx, ubx, first.x if first.status in SUCCESS else x0)
    second.iterations += first.iterations
    second.solve_time_s += first.solve_time_s
    return second


def _worker_run(args):
    structure, deadline, p, lbx, ubx, problem, guess, held = args
    if deadline is not None and time.monotonic() > deadline:
        return None  # the search's budget is spent: this start does not run
    built = nlp.build(structure)  # inherited: no construction
    return run_start(built, p, lbx, ubx, built.guess_vector(problem, guess), held)


def wall_limit(structure: nlp.Structure) -> float:
    """The wall time [s] one solve of ``structure`` may take: its ``max_wall_time``
    option (IPOPT keeps to it; fatrop, which has none, is stopped at it), else
    ``nlp.MAX_WALL_TIME_S``."""
    return float(dict(structure.options).get("max_wall_time", nlp.MAX_WALL_TIME_S))


def _stopped(job, limit_s: float | None) -> Outcome:
    structure, problem, guess = job[0], job[5], job[6]
    return stopped(structure.solver, nlp.build(structure).guess_vector(problem, guess), limit_s)


def solve_starts(built, problem, guesses, lbx, ubx, workers, margins=None, deadline=None, hold_first=True, bounded=False):
    """One outcome per guess (None for a start the ``deadline`` [time.monotonic()] cut off).
    ``hold_first``: a free duration is first held at the guess's (see :func:`run_start`).
    ``bounded``: fatrop's starts run in a worker stopped at the wall-time limit
    even where one process would do (and ``FATROP_IN_CHILD`` is off, as in a
    batch's workers): the search's wild starts, where fatrop can spin.
    Without ``fork`` (not POSIX), everything runs here."""
    jobs = []
    for guess in guesses:
        duration = guess.duration if problem.duration.free else problem.duration.value
        p = built.pack(problem, guess.winding, duration, margins)
        held = guess.duration if problem.duration.free and hold_first else None
        jobs.append((built.structure, deadline, p, lbx, ubx, problem, guess, held))
    fatrop = built.structure.solver == "fatrop"
    if (workers > 1 and len(jobs) > 1) or (fatrop and bounded):
        # Forked workers inherit the built solver: no construction in them, and
        # each makes its starts' initial vectors.
        # IPOPT keeps to its own wall-time limit; fatrop, which has none, is
        # bounded by the pool (its worker killed at the limit).
        limit = wall_limit(built.structure) if fatrop else None
        return fork_map(_worker_run, jobs, max(1, workers), limit, _stopped, isolate=fatrop and bounded)
    outcomes = []
    for job in jobs:
        if deadline is not None and time.monotonic() > deadline:
            outcomes.append(None)
            continue
        outcomes.append(run_start(built, *job[2:5], built.guess_vector(problem, job[6]), job[7]))
    return outcomes
