"""The plan: what a solve returns (:class:`Plan`), made from the solver's
outcome on a built NLP and audited (:func:`make_plan`).

The trajectory is the scheme's own polynomial; the audit (:mod:`armopt.audit`)
checks it densely between the nodes and replays its torques, and its verdict
decides the status: a converged plan that misses its tolerance or a limit is
not a success.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import phases
from .audit import CLEARANCE_TOLERANCE, Audit, audit
from .problem import Problem
from .run import SUCCESS
from .searchspace import _goal_state, base_winding
from .trajectory import Trajectory

#: a converged plan whose audit finds it misses its tolerance, or a limit between the nodes
VERDICT_STATUS = ("inaccurate", "violates-limits")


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
    #: whether the NLP's functions were compiled to C (see :attr:`jit`)
    compiled: bool = False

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
        return self.compiled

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


def make_plan(built, problem, outcome, guess, build_time, solve_time, starts, fallback=None) -> Plan:
    """The audited :class:`Plan` of ``outcome``, a solve of ``built`` for ``problem`` from ``guess``."""
    x = outcome.x
    duration = built.duration(problem, x)
    p = built.pack(problem, guess.winding, duration)
    trajectory = built.trajectory(x, p, duration)
    N = built.structure.intervals
    t = trajectory.state_poly.breaks
    states = trajectory.state_poly.at_breaks()
    tau = trajectory.torque_poly.at_breaks()
    # The scheme's own quadrature of the effort, as in the objective.
    effort = float(built.effort_call(x, p)[0][0, 0])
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
        compiled=built.compiled,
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


def mark_collision(plan: Plan) -> Plan:
    """A plan that collides between the points is not a success (issue 12's figure: -1e-4 m)."""
    if plan.success and plan.audit is not None and plan.audit.clearance < -CLEARANCE_TOLERANCE:
        plan.success, plan.status = False, "collision"
        plan.message += f"; collides between the points: clearance {plan.audit.contact.describe()}"
    return plan
