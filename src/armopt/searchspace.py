"""What the global search tries, and its settings in one place.

:class:`SearchDefaults` (every setting of the search, screen and refinement
included, each with what measured it), the *winding classes* (how many whole
turns each joint makes on the way: the goal's absolute angles are fixed only
modulo 2 pi per joint) that the limits allow and a problem's mirror symmetry,
and the starts: :class:`Guess` (a quintic from start to goal in a class, with
a bump and a wave), the start shapes of :data:`SHAPES`, and the lists the
search screens (:func:`structured_and_late`, :func:`random_guesses`,
:func:`global_starts`) and the local solve's (:func:`candidate_guesses`).
:mod:`armopt.search` runs them; docs/search.md gives the design and its
measurements.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from . import dynamics, geometry
from .problem import Problem, turns_within

TWO_PI = 2 * math.pi
SUCCESS = ("optimal", "acceptable")


# ---------------------------------------------------------------------- defaults, in one place
@dataclass(frozen=True)
class SearchDefaults:
    #: intervals of the screening mesh (the problem's own if it has fewer)
    coarse_intervals: int = 20
    #: ... or more, to take at least this many steps per pendulum period
    #: 2 pi sqrt((l1 + l2) / g) over the screened duration (None: no more).
    #: Measured on bench/global: a 3 s swing-up screened on 20 intervals ranks
    #: its fine optima poorly (swingup_weak_fixed 21.96 against 19.57 with 40)
    coarse_per_period: float | None = 40.0
    #: IPOPT iterations allowed to one screening start: measured on the bench
    #: set, the starts past 60 took 27% to 76% of the screen's iterations while
    #: nearly all of the ten best coarse optima converged within it
    coarse_max_iter: int = 60
    #: the screen's tolerance: its optima are polished on the problem's mesh
    coarse_tol: float = 1e-4
    #: wall time allowed to one screening start [s]: a bound far above the
    #: 60 iterations' need, so that the screen, and the plan, do not depend on
    #: the machine's load, and what a start that spins costs. Measured on
    #: bench/global over seeds 0, 1, 2: the slowest start that ended by itself
    #: took 0.15 s (IPOPT with obstacles; fatrop 0.14 s), 0.21 s with two busy
    #: loops beside the search on the 2 cores; one fatrop hop of
    #: free_duration_example (seed 2) spun in its restoration phase until
    #: stopped, which at 5 s took that search from 2.0 to 7.0 s (fatrop spun
    #: likewise on a goal of the goal map, (-1.8, -0.4)). Before the screen was
    #: compiled and on fatrop, a 2 s bound cut starts on a loaded machine and
    #: changed free_duration_example's plan: a machine 5x slower than this one
    #: loaded could do so at 1 s
    coarse_max_wall_s: float = 1.0
    #: the screen's solver: ``fatrop`` (in workers that the pool stops at
    #: ``coarse_max_wall_s``) or ``ipopt``; with obstacles always IPOPT (see
    #: :func:`armopt.search.screen_solver`)
    coarse_solver: str = "fatrop"
    #: distinct coarse optima refined on the problem's mesh: the coarse costs
    #: rank the fine ones loosely on long swings, and a fine solve from a coarse
    #: optimum costs a few coarse starts (measured: 4 missed swingup_serial_free's
    #: 17.72 and returned 20.33; over seeds 0, 1, 2 of bench/global, 12 missed
    #: free_duration_example's best at seed 1, past the 12th distinct coarse
    #: optimum by coarse cost, and 16 found it; with a third round of hops, whose
    #: finds crowd the cheapest coarse optima, 16 lost it again at seed 1, past
    #: the 19th, and 24 kept it: docs/search.md)
    refine: int = 24
    #: ... and any other within this relative cost of the best coarse one
    refine_within: float = 0.05
    #: whole turns per joint tried around the nearest class
    turns: int = 2
    #: ... of which only the classes whose total rotation |dq1| + |dq2| is within
    #: this of the least are kept [rad] (None: all of them). Measured on
    #: bench/global: the best plans of two_obstacles_fixed and serial_free_velocity
    #: turn q2 twice backwards (class (-1, -2)), which one turn never tries;
    #: all 25 classes of two turns would nearly triple the screen
    extra_rotation: float | None = 4 * math.pi
    #: a mirror-symmetric problem (:func:`mirror`) screens one class of each
    #: mirror pair: the other's optima are the mirror images, at the same cost.
    #: Measured on bench/global's three swing-ups: 108 of 180 structured starts
    #: (60 of 100), the same best plans (swingup_weak_fixed 19.5727 -> 19.5725)
    mirror: bool = True
    #: amplitude of the shaped starts [rad]
    amplitude: float = 2.0
    #: durations of a free window screened (log-spaced, end points included), besides the guess
    durations: int = 3
    #: ... the window's lower end among them. Measured on bench/global's eight
    #: free windows: 2 to 17 of its 24 to 30 starts converged, and they gave none
    #: of the ten hop parents on seven (on obstacle_mars_free one, from 10 cheap
    #: IPOPT starts), for 15% to 20% of the screen's iterations; left out, the same
    #: 16 plans (free_duration_example 20.2645 -> 20.2646) in 6% less time. The
    #: guess, the hops and the random starts still start short
    short_end: bool = False
    #: the shapes screened at a free window's other durations
    window_shapes: tuple = ("straight", "back-swing")
    #: ... and these too, but later: with the first round's hops, once that
    #: round's parents are chosen (:func:`late_guesses`). Measured on
    #: bench/global over seeds 0 to 5: the issue's example (free_duration_example)
    #: has its best plan, 20.2645 in class (0, -1), behind the shoulder
    #: back-swing from the window's long end (3.88 s; coarse 24.76, the cheapest
    #: coarse optimum), which the straight and back-swing there miss (91.2,
    #: 34.9). Screened with the others it reached 20.2645 at all six seeds
    #: (three before, from lucky hops), but its cheap coarse optima took the
    #: first round's parents' places: swingup_mars_free lost its hop-found best
    #: at three more seeds, 81 of 96 over the bench against 83. Screened late,
    #: the example at all six seeds and the same hits as before elsewhere on the
    #: eight problems that miss anywhere: 38 of their 48 searches against 35,
    #: for about 8% more time over the bench (docs/search.md)
    late_shapes: tuple = ("shoulder back-swing",)
    #: classes whose cheapest start costs more than this multiple of the
    #: cheapest class's (to follow) are not screened
    class_prune: float = 10.0
    #: ... but each keeps its straight start (at the first screened duration)
    pruned_straight: bool = True
    #: seeded random starts added to the structured ones
    random_starts: int = 16
    #: spread of the random bumps [rad]. Measured at 60116db on bench/global: 1.0
    #: reached the best known in 42 of 48 searches at seeds 0 to 2 (as 2.0 does;
    #: swingup_serial_free's 16.90 at seed 1 among them) but 36 at seeds 3 to 5
    #: against 40, and the brute-force best in 88 of 96 against 94; 3.0, 39 at seeds 0 to 2
    random_spread: float = 2.0
    #: basin-hopping: the best few distinct coarse optima, each perturbed this
    #: many times (seeded) and screened again. Measured at 6a2b807 over
    #: bench/global's seeds 0 to 5: 8 hops a parent reached the best known in 82
    #: of 96 searches against 86 with 6, in 5% more time
    hop_from: int = 10
    hops: int = 6
    #: ... then rounds around the incumbents: the best few distinct coarse
    #: optima of everything screened before the round, each perturbed this many
    #: times. Measured on bench/global over seeds 0 to 5 (96 searches,
    #: docs/search.md): one round of 3 x 8 after the first, 78 of 96 reached the
    #: best known plan; two rounds (with 24 refined), 84, in 14% more time;
    #: three, 83 in 24% more
    rehop_from: int = 3
    rehops: int = 8
    rehop_rounds: int = 2
    #: ... the last of which (of two or more: with one, it stays the
    #: incumbents') takes the cheapest optimum of each of the cheapest classes,
    #: not the cheapest optima whatever their class. Measured likewise: 87 of
    #: 96 against 84 (serial_free_velocity's best is in class (-1, -2), behind
    #: incumbents of (-1, -1) at two seeds), in the same time
    class_round: bool = True
    #: spread of a hop's bump and wave [rad], and of its log-duration.
    #: Measured at 78e9a39 on bench/global, seeds 0 to 2: 1.0 reached the best
    #: known in 39 of 48 searches against 42 (the brute-force best in 46 against
    #: 48) in 11% less time (median 4.60 s against 5.19 s); 2.0 in 38, in 7% more.
    #: A log-duration spread of 0.15 reached 40 (and a refined-mesh artefact), 0.4 reached 39
    hop_spread: float = 1.5
    hop_duration_spread: float = 0.25
    #: wall-time budget of a search [s] when the problem gives none
    budget_s: float = 30.0
    #: relative cost difference above which two optima of a class are distinct
    distinct_rel: float = 1e-6


    def coarse_options(self, solver: str = "ipopt") -> dict:
        """The solver's options for a screening start (``max_wall_time``: IPOPT
        keeps to it, armopt.run stops fatrop at it)."""
        options = {"max_iter": self.coarse_max_iter, "tol": self.coarse_tol, "max_wall_time": self.coarse_max_wall_s}
        if solver == "ipopt":
            options["acceptable_tol"] = 10 * self.coarse_tol
        return options


DEFAULTS = SearchDefaults()
MODES = ("global", "local")


# ---------------------------------------------------------------------- guesses
def _winding(winding) -> np.ndarray:
    """A class's whole turns per joint, (a, b), as floats (an int: the same for both)."""
    w = np.asarray(winding, dtype=float)
    if w.ndim == 0:
        return np.array([w, w])
    return w.copy() if w.shape == (2,) else np.broadcast_to(w, (2,)).copy()  # np.broadcast_to alone: 16 us a call


def goal_state(problem: Problem, winding) -> np.ndarray:
    """The goal state reached after ``winding`` = (a, b) extra whole turns of q1, q2
    (an int turns both)."""
    goal = problem.goal.state.copy()
    goal[:2] += TWO_PI * _winding(winding)
    return goal


_goal_state = goal_state  # the name the planner has used


def base_winding(problem: Problem) -> tuple[int, int]:
    """The class of a local solve, the one the others are counted from. For a
    goal given as a point: the same whole turns ``k`` for both joints (so the
    elbow angle ``q2 - q1`` changes by no more than IK's angles say) that move
    the joints least on average (IK returns angles in (-pi, pi]). Measured on
    the goal map: rounding each joint's turns separately lets the elbow wind,
    and cost 3x more on 50 of its 634 goals. For a goal given as angles, those
    angles exactly: (0, 0)."""
    if problem.goal.xy is None:
        return _within_ranges(problem, (0, 0))
    delta = np.array(problem.goal.q) - np.array(problem.start.q)
    k = int(-np.round(np.mean(delta) / TWO_PI))
    return _within_ranges(problem, (k, k))


def _angles_allow(problem: Problem, winding) -> bool:
    """Whether the goal's angles in class ``winding`` lie in ``limits.angles``."""
    if problem.limits.angles is None:
        return True
    turns = turns_within(problem.limits.angles, problem.goal.q)
    return all(lo <= k <= hi for k, (lo, hi) in zip(_winding(winding), turns))


def _within_ranges(problem: Problem, winding) -> tuple[int, int]:
    """``winding`` if ``limits.angles`` allow its goal angles, else the allowed
    class nearest to it (fewest extra turns, then least rotation; the elbow range
    too). The loader has checked that there is one."""
    if problem.limits.angles is None or (_angles_allow(problem, winding) and _elbow_allows(problem, winding)):
        return tuple(winding)
    (a_lo, a_hi), (b_lo, b_hi) = turns_within(problem.limits.angles, problem.goal.q)
    a0, b0 = winding
    # the nearest few representatives of each joint: enough to meet an elbow range
    a_range = sorted(range(a_lo, a_hi + 1), key=lambda a: abs(a - a0))[:8]
    b_range = sorted(range(b_lo, b_hi + 1), key=lambda b: abs(b - b0))[:8]
    allowed = [(a, b) for a in a_range for b in b_range if _elbow_allows(problem, (a, b))]
    start = problem.start.state[:2]
    return min(allowed, key=lambda c: (abs(c[0] - a0) + abs(c[1] - b0), float(np.abs(goal_state(problem, c)[:2] - start).sum()), c))


def _elbow_allows(problem: Problem, winding) -> bool:
    if problem.limits.elbow is None:
        return True
    goal = goal_state(problem, winding)
    lo, hi = problem.limits.elbow
    return lo - 1e-9 <= goal[1] - goal[0] <= hi + 1e-9


def winding_classes(problem: Problem, turns: int = DEFAULTS.turns, extra_rotation: float | None = DEFAULTS.extra_rotation) -> list[tuple[int, int]]:
    """The classes (a, b) within ``turns`` whole turns per joint of the nearest
    one that the elbow range allows, least total rotation first.

    With ``limits.elbow`` narrower than a turn, ``q2 - q1`` cannot wind, so
    ``b - a`` is fixed by where the goal's elbow angle falls in the range.
    """
    k0 = np.array(base_winding(problem))
    classes = []
    for i in range(-turns, turns + 1):
        for j in range(-turns, turns + 1):
            for extra in range(-2, 3) if problem.limits.elbow is not None else (0,):
                # An elbow range may need a class farther out in b - a.
                c = (int(k0[0] + i), int(k0[1] + j + extra))
                if c not in classes and _elbow_allows(problem, c):
                    classes.append(c)
    start = problem.start.state[:2]

    def rotation(c):
        return float(np.abs(goal_state(problem, c)[:2] - start).sum())

    classes.sort(key=lambda c: (rotation(c), c))
    if extra_rotation is not None and classes:
        least = rotation(classes[0])
        classes = [c for c in classes if rotation(c) <= least + extra_rotation + 1e-9]
    return passable(problem, classes)


def mirror(problem: Problem) -> tuple[int, int] | None:
    """The problem's mirror symmetry, if it has one: ``m`` such that the mirror
    image of a motion of class ``w`` (the goal's whole turns, as
    :attr:`Guess.winding`) is a motion of class ``m - w``, at the same cost.

    Reflecting the plane in a line through the shoulder maps each absolute link
    angle ``q`` to ``c - q`` (one ``c`` for both links) and each torque to its
    negative. The arm's energies depend on ``q2 - q1`` and, under gravity, on
    ``sin q``, so they are unchanged, under gravity when the line is vertical
    (``c = pi`` modulo 2 pi). ``q -> 2 q_start - q`` fixes the start; it is such
    a reflection when the start's two links lie on one line (``q1 = q2`` modulo
    pi), vertical under gravity, and it maps the goal onto itself, turned, when
    the goal's links lie on that line too: a swing-up from hanging to upright.
    The problem is symmetric when, besides, both ends are at rest and nothing in
    it has a side: no obstacles, no via points, elbow and joint ranges symmetric
    about the start's angles (torque, torque-rate and velocity limits bound
    magnitudes). None otherwise."""
    if problem.obstacles or problem.via or problem.goals:
        return None
    if any(problem.start.velocity) or any(problem.goal.velocity):
        return None
    qs, qg = np.array(problem.start.q, dtype=float), np.array(problem.goal.q, dtype=float)

    def whole(x) -> bool:  # a multiple of 2 pi
        return abs(x / TWO_PI - round(x / TWO_PI)) < 1e-9

    c = 2 * qs
    if not whole(c[0] - c[1]) or (problem.arm.gravity > 0 and not whole(c[0] - math.pi)):
        return None
    gap = c - 2 * qg  # the goal's image's angles minus the goal's: whole turns
    if not all(whole(x) for x in gap):
        return None
    limits = problem.limits
    if limits.elbow is not None and abs(sum(limits.elbow) - (c[1] - c[0])) > 1e-9:
        return None
    if limits.angles is not None and any(abs(lo + hi - ci) > 1e-9 for (lo, hi), ci in zip(limits.angles, c)):
        return None
    return int(round(gap[0] / TWO_PI)), int(round(gap[1] / TWO_PI))


def _mirror_used(problem: Problem, defaults: SearchDefaults) -> tuple[int, int] | None:
    """:func:`mirror`, where the search uses it (``defaults.mirror``)."""
    return mirror(problem) if defaults.mirror else None


def _twin(m: tuple[int, int], winding) -> tuple[int, int]:
    """The class of the mirror image of a motion of class ``winding`` (:func:`mirror`'s ``m``)."""
    return (int(m[0] - winding[0]), int(m[1] - winding[1]))


def screened_classes(problem: Problem, defaults: SearchDefaults = DEFAULTS) -> list[tuple[int, int]]:
    """The classes the screen tries: :func:`winding_classes`; of a mirror-symmetric
    problem (:func:`mirror`, ``defaults.mirror``) one of each mirror pair, the one
    fewer turns from the base class (so the base class itself; on a tie the one
    among the classes), which covers the mirror images of the classes too."""
    classes = winding_classes(problem, defaults.turns, defaults.extra_rotation)
    m = _mirror_used(problem, defaults)
    if m is None:
        return classes
    k0 = base_winding(problem)
    kept = []
    for c in classes:
        twin = _twin(m, c)
        nearer = min(tuple(c), twin, key=lambda w: (abs(w[0] - k0[0]) + abs(w[1] - k0[1]), w not in classes, w))
        if nearer not in kept:
            kept.append(nearer)
    return kept


def passable(problem: Problem, items: list, winding=lambda item: item) -> list:
    """The ``items`` (classes, or guesses with ``winding=lambda g: g.winding``)
    whose goal angles lie in the joint ranges (``limits.angles``: the others
    have no plan at all), and whose turn of link 1 does not sweep it through an
    obstacle (:func:`armopt.geometry.link1_sweep_clear`): link 1 pivots at the
    base, so such a class has no collision-free plan, and a solve from it only
    finds that out slowly (measured on obstacle.yaml: about 3 s a start). All
    of the in-range ones if none passes the sweep, for the planner to report
    the collision."""
    if problem.limits.angles is not None:
        items = [item for item in items if _angles_allow(problem, winding(item))]
    if not problem.obstacles:
        return items
    q1 = problem.start.state[0]
    kept = [item for item in items if geometry.link1_sweep_clear(problem, q1, goal_state(problem, winding(item))[0])]
    return kept or items


@dataclass(frozen=True)
class Guess:
    """A joint-space guess: quintic from start to goal (turned ``winding`` = (a, b)
    times, an int for both), plus ``bump`` [rad] times a smooth bump peaked at
    mid-time and ``wave`` [rad] times an antisymmetric one (ahead early, behind
    late, or the reverse), both vanishing with their rates at the ends."""

    label: str
    duration: float
    winding: tuple = (0, 0)
    bump: tuple[float, float] = (0.0, 0.0)
    wave: tuple[float, float] = (0.0, 0.0)
    #: a trajectory to perturb instead of the quintic (basin-hopping): it is
    #: stretched to ``duration`` and the bump and wave are added to it
    base: object = field(default=None, compare=False, repr=False)

    @property
    def turns(self) -> tuple[int, int]:
        return tuple(int(v) for v in _winding(self.winding))


#: Start shapes: name -> (bump, wave), each a pair per joint, in multiples of
#: the amplitude signed along the class's direction of motion of each joint
#: (the bump peaks at mid-time; the wave is ahead early and behind late).
SHAPES = {
    "straight": ((0.0, 0.0), (0.0, 0.0)),
    # first away from the goal, back through the hanging pose, then forward:
    "back-swing": ((-1.0, -1.0), (0.0, 0.0)),
    "shoulder back-swing": ((-1.0, 0.0), (0.0, 0.0)),
    "elbow back-swing": ((0.0, -1.0), (0.0, 0.0)),
    "late swing": ((0.0, 0.0), (-1.0, -1.0)),
}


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


# s^3 (1 - s)^3 and s^3 (1 - s)^3 (1 - 2 s), scaled to a peak of 1, with their
# first two derivatives in s: both vanish with rate and acceleration at the ends.
_WAVE_SCALE = 1.0 / float(np.max(np.abs([x**3 * (1 - x) ** 3 * (1 - 2 * x) for x in np.linspace(0, 1, 2001)])))


def _bump_terms(s):
    b = 64 * s**3 * (1 - s) ** 3
    bd = 64 * (3 * s**2 * (1 - s) ** 3 - 3 * s**3 * (1 - s) ** 2)
    bdd = 64 * (6 * s * (1 - s) ** 3 - 18 * s**2 * (1 - s) ** 2 + 6 * s**3 * (1 - s))
    return b, bd, bdd


def _wave_terms(s):
    # w = k (s^3 (1-s)^3)(1 - 2 s) = k/64 * b * (1 - 2 s)
    b, bd, bdd = (v / 64 for v in _bump_terms(s))
    k = _WAVE_SCALE
    return k * b * (1 - 2 * s), k * (bd * (1 - 2 * s) - 2 * b), k * (bdd * (1 - 2 * s) - 4 * bd)


def guess_motion(problem: Problem, guess: Guess, t: np.ndarray):
    """Angles, rates and accelerations of a guess at times ``t``: each shape (len(t), 2)."""
    start, goal = problem.start.state, goal_state(problem, guess.winding)
    T = guess.duration
    if guess.base is not None:
        # The base motion stretched to T: rates scale with T_base / T.
        ratio = guess.base.duration / T
        tb = np.clip(np.asarray(t, dtype=float) * ratio, 0.0, guess.base.duration)
        x, rate = guess.base.state(tb), guess.base.state_rate(tb)
        q, qd, qdd = x[:, :2], x[:, 2:] * ratio, rate[:, 2:] * ratio**2
    else:
        q, qd, qdd = _quintic(start[:2], start[2:], goal[:2], goal[2:], T, t)
    s = np.asarray(t)[:, None] / T
    for amplitude, terms in ((guess.bump, _bump_terms), (guess.wave, _wave_terms)):
        if any(amplitude):
            a = np.asarray(amplitude, dtype=float)
            v, vd, vdd = terms(s)
            q, qd, qdd = q + a * v, qd + a * vd / T, qdd + a * vdd / T**2
    return q, qd, qdd


def guess_costs(problem: Problem, guesses: list[Guess], samples: int = 41) -> list[float]:
    """The cost of following each guess exactly (torques by inverse dynamics,
    Simpson's rule): an upper bound on its class's optimum where it meets the
    limits. The inverse dynamics of all in one call (each column on its own:
    the same numbers as one call a guess). A call a guess cost 0.24 ms, most of
    the time the parent spent making a search's starts while the workers
    waited: heavy_torque_free 243 -> 131 ms, the 16 problems of bench/global
    2.24 -> 1.21 s, the same starts in the same order."""
    if not guesses:
        return []
    arm = problem.arm
    motions = [guess_motion(problem, guess, np.linspace(0.0, guess.duration, samples)) for guess in guesses]
    q, qd, qdd = (np.concatenate([motion[i] for motion in motions]) for i in range(3))
    u = np.asarray(dynamics.generalized_forces(q.T, qd.T, qdd.T, arm.parameters)).T
    weights = np.ones(samples)
    weights[1:-1:2], weights[2:-1:2] = 4, 2
    costs = []
    for i, guess in enumerate(guesses):
        tau = np.linalg.solve(arm.actuation_matrix, u[i * samples : (i + 1) * samples].T).T
        effort = float(np.sum(weights * np.sum(tau**2, axis=1)) * guess.duration / (3 * (samples - 1)))
        costs.append(problem.cost.effort * effort + (problem.cost.time * guess.duration if problem.duration.free else 0.0))
    return costs


def _ee_path(problem: Problem, guess: Guess, samples: int = 60) -> np.ndarray:
    t = np.linspace(0, guess.duration, samples)
    q, _, _ = guess_motion(problem, guess, t)
    return problem.arm.fk_many(q)


def _joint_path(problem: Problem, guess: Guess, samples: int = 60) -> np.ndarray:
    q, _, _ = guess_motion(problem, guess, np.linspace(0, guess.duration, samples))
    return q


def _side(path: np.ndarray, centre) -> float:
    """Total angle the path turns around ``centre``: its sign tells the side passed."""
    angles = np.unwrap(np.arctan2(path[:, 1] - centre[1], path[:, 0] - centre[0]))
    return angles[-1] - angles[0]


@functools.lru_cache(maxsize=128)
def _obstacle_guesses(problem: Problem, duration: float, winding) -> tuple[Guess, ...]:
    """For each obstacle and each side of it, the smallest joint-space bump whose
    end-effector path clears every obstacle with a margin and passes on that side.
    Memoised (about 0.1 s a call: the screen and the local solve's guess ask alike)."""
    # Clear of every obstacle with a margin: 5% of the reach for the tip alone;
    # 1% for the whole arm, whose links pass near an obstacle by the base far
    # more often (at 5% no bump kept link 1 clear of a post by the base).
    whole_arm = getattr(problem, "collision", "arm") != "end-effector"
    margin = (0.01 if whole_arm else 0.05) * sum(problem.arm.lengths)
    directions = [np.array([math.cos(a), math.sin(a)]) for a in np.linspace(0, TWO_PI, 16, endpoint=False)]
    magnitudes = np.linspace(0.2, 3.0, 15)
    candidates = [Guess("straight", duration, winding)]
    candidates += [Guess("bump", duration, winding, tuple(m * d)) for m in magnitudes for d in directions]
    # Every candidate's joint path at once (the straight path plus its bump),
    # 60 samples each: one clearance call for all (the whole arm's, or the
    # tip's with collision: end-effector), one forward kinematics for those clear.
    samples = 60
    straight = _joint_path(problem, candidates[0], samples)
    shape = _bump_terms(np.linspace(0.0, 1.0, samples)[:, None])[0]  # (samples, 1)
    bumps = np.array([c.bump for c in candidates])  # (n, 2)
    paths = straight[None] + bumps[:, None, :] * shape[None]
    clear = geometry.clearance(problem, paths.reshape(-1, 2)).reshape(len(candidates), samples).min(axis=1) >= margin
    tips = problem.arm.fk_many(paths[clear].reshape(-1, 2)).reshape(-1, samples, 2) if clear.any() else []
    scored = [(float(np.hypot(*c.bump)), c, tip) for c, tip in zip([c for c, ok in zip(candidates, clear) if ok], tips)]
    guesses = []
    for i, obstacle in enumerate(problem.obstacles):
        if getattr(obstacle, "shape", "circle") == "wall":
            continue  # a half-plane has no sides to pass it by
        for side, sign in (("left", 1.0), ("right", -1.0)):
            options = [(size, c) for size, c, path in scored if np.sign(_side(path, obstacle.center)) == sign]
            if options:
                _, best = min(options, key=lambda item: item[0])
                if all(g.bump != best.bump for g in guesses):  # one bump may pass several obstacles
                    guesses.append(Guess(f"obstacle {i} {side}", best.duration, best.winding, best.bump))
    if not guesses:  # nothing clears: fall back on the straight guess
        guesses.append(Guess("straight", duration, winding))
    return tuple(guesses)


def _label(duration: float, winding, k0, shape: str) -> str:
    turns = tuple(int(w - k) for w, k in zip(_winding(winding), k0))
    return f"T={duration:.3g}s, class {turns[0]:+d},{turns[1]:+d}, {shape}"


# ---------------------------------------------------------------------- the local multi-start
def default_starts(problem: Problem) -> int:
    """How many starts a *local* solve tries by default: several where local optima abound."""
    return 6 if (problem.duration.free or problem.obstacles) else 1


def candidate_guesses(problem: Problem, starts: int | None = None) -> list[Guess]:
    """The local multi-start's guesses in order of preference, at most ``starts``:
    the nearest class and the same goal one turn of both joints the other way,
    a few durations of a free window, and the obstacle bumps."""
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
        delta = np.mean(np.array(problem.goal.q) + TWO_PI * np.array(k0) - np.array(problem.start.q))
        step = -1 if delta > 0 else 1
        windings.append((k0[0] + step, k0[1] + step))
    # Durations outer, turns inner: a small budget still sees both turns.
    guesses: list[Guess] = []
    for duration in durations:
        for winding in windings:
            label = f"T={duration:.3g}s" + (f", turn {winding[0] - k0[0]:+d}" if winding != k0 else "")
            if problem.obstacles:
                family = [Guess(f"{label}, {g.label}", duration, winding, g.bump) for g in _obstacle_guesses(problem, duration, winding)]
            else:
                family = [Guess(label, duration, winding)]
            guesses += [g for g in family if g not in guesses and _angles_allow(problem, g.winding)]
            if len(guesses) >= count:  # the obstacle families cost ~0.1 s each: no more than needed
                return guesses[:count]
    return guesses[:count]


# ---------------------------------------------------------------------- the global search's starts
def inner_window(duration) -> tuple[float, float]:
    """A free window's ends pulled in by 3%, where the search's starts are drawn (not on
    a bound); a window narrower than that, its geometric middle at both ends."""
    lo, hi = duration.min * 1.03, duration.max * 0.97
    if hi < lo:
        lo = hi = math.sqrt(duration.min * duration.max)
    return lo, hi


def _durations(problem: Problem, count: int, short_end: bool = True) -> list[float]:
    """The user's guess, then ``count`` durations log-spaced across the whole window
    (``short_end`` False: but its lower end)."""
    d = problem.duration
    if not d.free:
        return [float(d.value)]
    # Log-spaced across the whole window, its ends pulled in by 3% so the
    # start is not on a bound; the user's guess first.
    lo, hi = inner_window(d)
    grid = [float(v) for v in np.geomspace(lo, hi, count)] if hi > lo else [float(d.guess)]
    if not short_end and len(grid) > 1:
        grid = grid[1:]
    return [float(d.guess)] + [v for v in grid if not math.isclose(v, d.guess, rel_tol=0.1)]


def _shaped(problem: Problem, duration: float, winding, shape: str, amplitude: float) -> Guess:
    bump, wave = (np.array(v) for v in SHAPES[shape])
    goal = goal_state(problem, winding)
    # Each joint's direction of motion in this class (a joint that barely moves
    # takes the shoulder's).
    delta = goal[:2] - problem.start.state[:2]
    lead = np.sign(delta[0]) or 1.0
    direction = np.where(np.abs(delta) > 0.3, np.sign(delta), lead) * amplitude
    label = _label(duration, winding, base_winding(problem), shape)
    return Guess(label, duration, tuple(winding), tuple(bump * direction), tuple(wave * direction))


def _class_shapes(problem: Problem, duration: float, winding, shape: str, defaults: SearchDefaults, m=None) -> list[Guess]:
    """The ``shape`` start of class ``winding``; of a mirror-symmetric problem (``m``
    from :func:`mirror`), also the mirror image of its twin class's ``shape`` start
    (the twin is not screened), where that is another motion: a shape's direction
    follows each joint's motion in its class, the mirror image's the reverse, except
    for a joint that barely moves (the folded reach's shoulder), which takes the
    shoulder's or, that too still, a fixed one."""
    guesses = [_shaped(problem, duration, winding, shape, defaults.amplitude)]
    twin = None if m is None else _twin(m, winding)
    if twin is not None and twin != tuple(winding):
        other = _shaped(problem, duration, twin, shape, defaults.amplitude)
        image = Guess(_label(duration, winding, base_winding(problem), f"{shape}, mirrored"), duration, tuple(winding),
                      tuple(-v for v in other.bump), tuple(-v for v in other.wave))
        if not _same_motion(image, guesses[0]):
            guesses.append(image)
    return guesses


def _classes_worth_trying(problem: Problem, classes, durations, defaults: SearchDefaults, costs: dict | None = None) -> list:
    """The classes whose cheapest start (any shape, any screened duration) costs
    at most ``defaults.class_prune`` times the cheapest class's to follow (guess
    costs bound their optima from above at 2x to 7x, measured). Over every
    duration: on the issue's example the best class costs 14x the cheapest to
    follow at the guessed 1 s, and is the cheapest at 3.9 s. ``costs``: guess
    costs already known (:func:`_costs_of`), added to."""
    m = _mirror_used(problem, defaults)
    starts = {w: [g for shape in SHAPES for d in durations for g in _class_shapes(problem, d, w, shape, defaults, m)] for w in classes}
    costs = _costs_of(problem, [g for gs in starts.values() for g in gs], {} if costs is None else costs)
    cost = {w: min(costs[g] for g in gs) for w, gs in starts.items()}
    best = min(cost.values())
    return [w for w in classes if cost[w] <= defaults.class_prune * best]


def _costs_of(problem: Problem, guesses: list[Guess], costs: dict) -> dict:
    """``costs`` (guess -> its cost, :func:`guess_costs`) with those of ``guesses`` added, in one call."""
    missing = list(dict.fromkeys(g for g in guesses if g not in costs))
    costs.update(zip(missing, guess_costs(problem, missing)))
    return costs


def structured_guesses(problem: Problem, defaults: SearchDefaults = DEFAULTS) -> list[Guess]:
    """Classes x shapes x durations, in an order a small budget still profits from:
    the straight shape of every class first, then the other shapes ranked by
    their cost to follow. A free window's other durations get
    ``defaults.window_shapes`` only (the straight and the back-swing; the
    shoulder back-swing comes later, :func:`late_guesses`: measured, the
    winners of the bench set came from the guess's duration or these shapes)."""
    return structured_and_late(problem, defaults)[0]


def late_guesses(problem: Problem, defaults: SearchDefaults = DEFAULTS) -> list[Guess]:
    """A free window's ``defaults.late_shapes`` at its durations other than the
    guess, for the classes :func:`structured_guesses` screens, ranked by their
    cost to follow; none that is one of those starts. The screen runs them with
    the first round's hops, after that round's parents are chosen, so their
    optima are parents of the later rounds only (``SearchDefaults.late_shapes``)."""
    return structured_and_late(problem, defaults)[1]


def structured_and_late(problem: Problem, defaults: SearchDefaults = DEFAULTS) -> tuple[list[Guess], list[Guess]]:
    """:func:`structured_guesses` and :func:`late_guesses` from one pass over the
    guess costs: 0.24 s on heavy_torque_free, where the late starts made apart
    took 0.39 s, most of it making the structured ones again."""
    durations = _durations(problem, defaults.durations, defaults.short_end)
    screened = screened_classes(problem, defaults)
    costs: dict = {}  # guess -> its cost to follow, each computed once
    classes = _classes_worth_trying(problem, screened, durations, defaults, costs)
    m = _mirror_used(problem, defaults)
    guesses: list[Guess] = []
    for shape in SHAPES:
        for duration in durations:
            if duration != durations[0] and shape not in defaults.window_shapes:
                continue
            for winding in classes:
                guesses += _class_shapes(problem, duration, winding, shape, defaults, m)
    if problem.obstacles:
        for duration in durations[:2]:
            for winding in classes[:2]:
                for g in _obstacle_guesses(problem, duration, winding):
                    if g.label != "straight":
                        label = _label(duration, winding, base_winding(problem), g.label)
                        guess = Guess(label, duration, tuple(winding), g.bump)
                        # a side the straight guess already passes on has no bump: the same start twice
                        # (obstacle_mars_free had 4 of its 65 so, two_obstacles_fixed 1 of 61)
                        if not any(_same_motion(guess, other) for other in guesses):
                            guesses.append(guess)
    head = [g for g in guesses if g.label.endswith("straight")]
    rest = [g for g in guesses if not g.label.endswith("straight")]
    rest = sorted(rest, key=_costs_of(problem, rest, costs).__getitem__)
    # A class pruned by its guesses' cost keeps its straight start, last: the
    # cost to follow a guess ranks classes loosely, and a class that no start
    # tries is left to the random ones. Measured on the goal map, goal (-1, 1.2)
    # with the positive elbow: class (-1, -2)'s straight guess follows at 4745,
    # over 10 times the cheapest class's, and reaches the best optimum, 59.2
    # against 122.9 from the classes kept.
    pruned = [w for w in screened if w not in classes] if defaults.pruned_straight else []
    tail = [g for w in pruned for g in _class_shapes(problem, durations[0], w, "straight", defaults, m)]
    structured = head + rest + tail
    late = [g for shape in defaults.late_shapes for duration in durations[1:] for winding in classes
            for g in _class_shapes(problem, duration, winding, shape, defaults, m)]
    late = [g for g in late if not any(_same_motion(g, other) for other in structured)]
    return structured, sorted(late, key=_costs_of(problem, late, costs).__getitem__)


def random_guesses(problem: Problem, count: int, seed: int | tuple, defaults: SearchDefaults = DEFAULTS, tag: str = "") -> list[Guess]:
    """``count`` seeded random starts: a random allowed class (nearer ones likelier),
    random bump and wave, and for a free duration a log-uniform duration.
    Labelled ``random i`` and ``tag`` (another list's random starts say whose)."""
    rng = np.random.default_rng(seed)
    classes = screened_classes(problem, defaults)
    weights = np.array([1.0 / (1 + i) for i in range(len(classes))])
    weights /= weights.sum()
    # rng.choice(len(classes), p=weights) as numpy draws it (one uniform, then the
    # cumulative weights searched), 50 us a call less: 100000 starts took 13 s to draw
    cdf = weights.cumsum()
    cdf /= cdf[-1]
    d = problem.duration
    window = inner_window(d) if d.free else None
    k0 = base_winding(problem)
    guesses = []
    for i in range(count):
        winding = classes[int(cdf.searchsorted(rng.random(), side="right"))]
        duration = float(np.exp(rng.uniform(np.log(window[0]), np.log(window[1])))) if d.free else float(d.value)
        bump = tuple(float(v) for v in rng.normal(0.0, defaults.random_spread, 2))
        wave = tuple(float(v) for v in rng.normal(0.0, defaults.random_spread, 2))
        guesses.append(Guess(_label(duration, winding, k0, f"random {i}{tag}"), duration, tuple(winding), bump, wave))
    return guesses


def global_starts(problem: Problem, starts: int | None, seed: int, defaults: SearchDefaults = DEFAULTS) -> list[Guess]:
    """The starts of a global search: exactly ``starts`` of them if given (the
    structured ones first, then the late ones, then random ones; :func:`armopt.search._screen`
    runs the late ones with the first round's hops), else all structured plus
    ``defaults.random_starts`` random ones (and :func:`armopt.search._screen` adds the late
    ones to the first round's hops)."""
    return _global_starts(problem, starts, seed, defaults, *structured_and_late(problem, defaults))


def _global_starts(problem: Problem, starts: int | None, seed: int, defaults: SearchDefaults, structured: list, late: list) -> list[Guess]:
    """:func:`global_starts` from the structured and late starts already made."""
    if starts is None:
        return structured + random_guesses(problem, defaults.random_starts, seed, defaults)
    structured = structured + late
    starts = int(starts)
    if starts <= len(structured):
        return structured[:starts]
    return structured + random_guesses(problem, starts - len(structured), seed, defaults)

def _same_motion(a: Guess, b: Guess) -> bool:
    """Whether two guesses are the same motion (whatever their labels)."""
    return (a.base is None and b.base is None and a.duration == b.duration and a.turns == b.turns
            and tuple(a.bump) == tuple(b.bump) and tuple(a.wave) == tuple(b.wave))

def _plain(guess: Guess) -> bool:
    """A plain quintic from start to goal (in its class, at its duration)."""
    return guess.base is None and not any(guess.bump) and not any(guess.wave)
