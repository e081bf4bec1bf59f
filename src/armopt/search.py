"""Initial guesses and the search over them.

A guess is a joint-space motion from the start to one of the goal's windings;
the search decides which guesses to try and which optimum to keep. It knows the
problem, never the NLP: :mod:`armopt.planner` turns a guess into a vector.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .problem import Problem

TWO_PI = 2 * math.pi


def _goal_state(problem: Problem, winding: int) -> np.ndarray:
    goal = problem.goal.state.copy()
    goal[:2] += TWO_PI * winding
    return goal


def base_winding(problem: Problem) -> int:
    """For a goal given as a point, the turn of the goal angles nearest the start.

    IK returns q1 in (-pi, pi]; the same configuration is reached at q + 2 pi k,
    and the planner starts from the k that moves the joints least.
    """
    if problem.goal.xy is None:
        return 0
    delta = np.array(problem.goal.q) - np.array(problem.start.q)
    return int(-np.round(np.mean(delta) / TWO_PI))


@dataclass(frozen=True)
class Guess:
    """A joint-space guess: quintic from start to goal (turned ``winding`` times),
    plus ``bump`` [rad] times a smooth bump that vanishes with its rates at both ends."""

    label: str
    duration: float
    winding: int = 0
    bump: tuple[float, float] = (0.0, 0.0)


def _quintic(q0, v0, q1, v1, duration, t):
    """Per-joint quintic with the given end angles and rates and zero end accelerations."""
    T = duration
    s = np.asarray(t)[:, None] / T
    d = q1 - q0
    # Coefficients in s for position (rates scaled by T).
    a0, a1 = q0, v0 * T
    a3 = 10 * d - (6 * v0 + 4 * v1) * T
    a4 = -15 * d + (8 * v0 + 7 * v1) * T
    a5 = 6 * d - (3 * v0 + 3 * v1) * T
    q = a0 + a1 * s + a3 * s**3 + a4 * s**4 + a5 * s**5
    qd = (a1 + 3 * a3 * s**2 + 4 * a4 * s**3 + 5 * a5 * s**4) / T
    qdd = (6 * a3 * s + 12 * a4 * s**2 + 20 * a5 * s**3) / T**2
    return q, qd, qdd


def guess_motion(problem: Problem, guess: Guess, t: np.ndarray):
    """Angles, rates and accelerations of a guess at times ``t``: each shape (len(t), 2)."""
    start, goal = problem.start.state, _goal_state(problem, guess.winding)
    q, qd, qdd = _quintic(start[:2], start[2:], goal[:2], goal[2:], guess.duration, t)
    if any(guess.bump):
        s = np.asarray(t)[:, None] / guess.duration
        T = guess.duration
        b = np.array(guess.bump)
        q = q + b * 64 * s**3 * (1 - s) ** 3
        qd = qd + b * 64 * (3 * s**2 * (1 - s) ** 3 - 3 * s**3 * (1 - s) ** 2) / T
        qdd = qdd + b * 64 * (6 * s * (1 - s) ** 3 - 18 * s**2 * (1 - s) ** 2 + 6 * s**3 * (1 - s)) / T**2
    return q, qd, qdd


def _ee_path(problem: Problem, guess: Guess, samples: int = 60) -> np.ndarray:
    t = np.linspace(0, guess.duration, samples)
    q, _, _ = guess_motion(problem, guess, t)
    return problem.arm.fk_many(q)


def _clearance(problem: Problem, path: np.ndarray) -> float:
    return min((np.hypot(*(path - o.center).T).min() - o.radius for o in problem.obstacles), default=np.inf)


def _side(path: np.ndarray, centre) -> float:
    """Total angle the path turns around ``centre``: its sign tells the side passed."""
    angles = np.unwrap(np.arctan2(path[:, 1] - centre[1], path[:, 0] - centre[0]))
    return angles[-1] - angles[0]


def _obstacle_guesses(problem: Problem, duration: float, winding: int) -> list[Guess]:
    """For each obstacle and each side of it, the smallest joint-space bump whose
    end-effector path clears every obstacle with a margin and passes on that side."""
    margin = 0.05 * sum(problem.arm.lengths)
    directions = [np.array([math.cos(a), math.sin(a)]) for a in np.linspace(0, TWO_PI, 16, endpoint=False)]
    magnitudes = np.linspace(0.2, 3.0, 15)
    candidates = [Guess("straight", duration, winding)]
    candidates += [Guess("bump", duration, winding, tuple(m * d)) for m in magnitudes for d in directions]
    scored = []
    for candidate in candidates:
        path = _ee_path(problem, candidate)
        if _clearance(problem, path) >= margin:
            scored.append((float(np.hypot(*candidate.bump)), candidate, path))
    guesses = []
    for i, obstacle in enumerate(problem.obstacles):
        for side, sign in (("left", 1.0), ("right", -1.0)):
            options = [(size, c) for size, c, path in scored if np.sign(_side(path, obstacle.center)) == sign]
            if options:
                _, best = min(options, key=lambda item: item[0])
                if all(g.bump != best.bump for g in guesses):  # one bump may pass several obstacles
                    guesses.append(Guess(f"obstacle {i} {side}", best.duration, best.winding, best.bump))
    if not guesses:  # nothing clears: fall back on the straight guess
        guesses.append(Guess("straight", duration, winding))
    return guesses


def default_starts(problem: Problem) -> int:
    """How many starts ``solve`` tries by default: several where local optima abound."""
    return 6 if (problem.duration.free or problem.obstacles) else 1


def candidate_guesses(problem: Problem, starts: int | None = None) -> list[Guess]:
    """The multi-start's guesses in order of preference, at most ``starts`` of them."""
    count = default_starts(problem) if starts is None else max(1, int(starts))
    k0 = base_winding(problem)
    if problem.duration.free:
        d = problem.duration
        # The guess, then a short and a long one a quarter of the way in from
        # each end of the (logarithmic) range.
        spread = [float(v) for v in np.geomspace(d.min, d.max, 5)[[3, 1]]]
        durations = [d.guess] + [v for v in spread if not math.isclose(v, d.guess, rel_tol=0.05)]
    else:
        durations = [problem.duration.value]
    windings = [k0]
    if problem.goal.xy is not None:
        # The same goal one turn the other way: a swing through the other side.
        delta = np.mean(np.array(problem.goal.q) + TWO_PI * k0 - np.array(problem.start.q))
        windings.append(k0 - 1 if delta > 0 else k0 + 1)
    # Durations outer, turns inner: a small budget still sees both turns.
    guesses: list[Guess] = []
    for duration in durations:
        for winding in windings:
            label = f"T={duration:.3g}s" + (f", turn {winding - k0:+d}" if winding != k0 else "")
            if problem.obstacles:
                family = [Guess(f"{label}, {g.label}", duration, winding, g.bump) for g in _obstacle_guesses(problem, duration, winding)]
            else:
                family = [Guess(label, duration, winding)]
            guesses += [g for g in family if g not in guesses]
    return guesses[:count]
