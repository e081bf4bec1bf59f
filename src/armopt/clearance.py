"""Obstacles cleared between the collocation points: a solution whose links
cut an obstacle between the points is solved again with that body's required
clearance from that obstacle raised (docs/collision.md)."""

from __future__ import annotations

import numpy as np

from . import geometry, nlp
from .audit import CLEARANCE_TOLERANCE, OBSTACLE_SAMPLES
from .run import SUCCESS, run


def clear_best(built, problem, ranked, lbx, ubx):
    """The best converged ``(outcome, guess)`` of ``ranked`` that clears every
    obstacle densely once inflated where it cuts in; else the best as it is.
    Returns the outcome, its guess, the margins (or None) and the extra solve time [s]."""
    extra_time = 0.0
    for outcome, guess in ranked:
        if outcome.status not in SUCCESS:
            break
        cleared, margins, extra = clear_densely(built, problem, guess, outcome, lbx, ubx)
        extra_time += extra
        if cleared.status in SUCCESS and dense_clearance(built, problem, cleared, guess) >= -CLEARANCE_TOLERANCE:
            return cleared, guess, margins, extra_time
    return ranked[0][0], ranked[0][1], None, extra_time


def dense_clearance(built, problem, outcome, guess) -> float:
    duration = built.duration(problem, outcome.x)
    trajectory = built.trajectory(outcome.x, built.pack(problem, guess.winding, duration), duration)
    return float(geometry.clearance(problem, trajectory.state(trajectory.sample(OBSTACLE_SAMPLES))[:, :2]).min())


def clear_densely(built, problem, guess, outcome, lbx, ubx, rounds: int = 6):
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
