"""The search for the best of the local optima.

A local solve of the collocation NLP stays near the motion it starts from: in
the *winding class* of its guess (how many whole turns each joint makes on the
way, since the goal's absolute angles are fixed only modulo 2 pi per joint) and
near the guess's *shape* (a direct reach, or a swing back through the hanging
pose first). The global search therefore

1. takes the starts of :mod:`armopt.searchspace`: the classes ``(a, b)`` that the
   limits allow (``limits.elbow`` fixes ``b - a``), the start shapes of
   :data:`armopt.searchspace.SHAPES`, durations across the whole window of a free
   duration, and seeded random perturbations;
2. *screens* every start cheaply: a coarse mesh (:func:`coarse_intervals`, the
   settings of :data:`armopt.searchspace.DEFAULTS`), explicit dynamics, in parallel
   over the cores, then hops around the best coarse optima (basin-hopping);
3. *refines* the best few distinct coarse optima on the problem's own mesh,
   warm-started from their coarse trajectories, and keeps the cheapest.

It knows the problem and a :class:`LocalSolver` (what :mod:`armopt.planner`
hands it: one NLP structure, ready to solve from guesses), never the NLP's
vectors. docs/search.md gives the design and its measurements.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from .problem import Problem
from .searchspace import (
    DEFAULTS,
    SHAPES,
    SUCCESS,
    Guess,
    SearchDefaults,
    _class_shapes,
    _durations,
    _global_starts,
    _mirror_used,
    _plain,
    _same_motion,
    _twin,
    _winding,
    base_winding,
    candidate_guesses,
    guess_costs,
    inner_window,
    random_guesses,
    screened_classes,
    structured_and_late,
    winding_classes,
)


def screen_solver(problem: Problem, defaults: SearchDefaults = DEFAULTS) -> str:
    """The screen's solver: ``defaults.coarse_solver``, but IPOPT with obstacles.
    Measured on bench/global: with obstacles fatrop's screen converges far less
    often (elbow_obstacle_fixed: 22 of 101 starts against 48) and
    two_obstacles_fixed's search ends 0.24% above its best (75.699 against
    75.512 from IPOPT's screen); without them fatrop screens 1.7x faster and
    found the same optima (within 1e-5) or better ones."""
    return "ipopt" if problem.obstacles else defaults.coarse_solver


def coarse_intervals(problem: Problem, defaults: SearchDefaults = DEFAULTS) -> int:
    """The screening mesh's interval count: ``defaults.coarse_intervals``, or
    more for a long motion under gravity, so that a step resolves the swing
    (``coarse_per_period`` steps per pendulum period of the stretched arm), at
    most the problem's own count. The screened duration is the fixed one, or
    the geometric middle of a free window."""
    n = defaults.coarse_intervals
    arm, d = problem.arm, problem.duration
    if defaults.coarse_per_period and arm.gravity > 0:
        period = 2 * math.pi * math.sqrt(sum(arm.lengths) / arm.gravity)
        duration = math.sqrt(d.min * d.max) if d.free else d.value
        n = max(n, math.ceil(duration / period * defaults.coarse_per_period))
    return min(problem.transcription.intervals, n)


#: A plain reach is searched when another class's or shape's cost of following
#: (inverse dynamics along the guess) is below this multiple of the direct
#: reach's. Measured: those guess costs run 2x to 7x their classes' optima; the
#: basic reach's nearest rival guess is at 1.85x (its optimum 170 against 111).
COMPETITIVE = 1.5


def has_alternatives(problem: Problem) -> str | None:
    """Why this problem may have several local optima worth a search, or None.

    Free durations, obstacles and torque or velocity limits always may. A plain
    fixed-duration reach does when another class or shape is not clearly
    costlier to follow than the direct reach of the nearest class (an upper
    bound on its optimum): a weak-motor swing-up, or a long duration that makes
    a swing through the hanging pose cheap.
    """
    if problem.duration.free:
        return "free duration"
    if problem.obstacles:
        return "obstacles"
    if problem.limits.torque is not None or problem.limits.velocity is not None:
        return "torque or velocity limits"
    duration = float(problem.duration.value)
    k0 = base_winding(problem)
    classes = winding_classes(problem)
    if any((b - a) != (k0[1] - k0[0]) for a, b in classes):
        # The elbow may wind (no limits.elbow forbids it): such classes are not
        # judged by their guesses. Measured on the basic reach: class (-1, -2)
        # follows at over 8 times the direct reach's cost, yet its optimum is
        # 105.07 against 110.99; only the search finds it.
        return "the elbow may wind (a class with a net elbow turn)"
    # A mirror twin's guesses are its class's mirror images, at the same cost: judged there.
    m = _mirror_used(problem, DEFAULTS)
    rivals = [(winding, shape, guess) for winding in screened_classes(problem) for shape in SHAPES
              for guess in _class_shapes(problem, duration, winding, shape, DEFAULTS, m)
              if not (winding == k0 and _plain(guess))]  # not the direct reach itself
    direct, *costs = guess_costs(problem, [Guess("direct", duration, k0)] + [guess for _, _, guess in rivals])
    for (winding, shape, _), cost in zip(rivals, costs):
        if cost < COMPETITIVE * direct:
            return f"class {winding[0] - k0[0]:+d},{winding[1] - k0[1]:+d} {shape} is competitive"
    return None


# ---------------------------------------------------------------------- the search
class LocalSolver(Protocol):
    """What the planner hands the search: one NLP structure, ready to solve."""

    intervals: int

    def solve_guesses(self, guesses: list[Guess], workers: int, deadline: float | None) -> list: ...

    def polish(self, source: "LocalSolver", pairs: list, workers: int) -> list:
        """One outcome per (guess, outcome-of-``source``) pair, solved on this
        structure from that solution (else from the guess; ``None``: the guess alone)."""
        ...

    def trajectory_of(self, outcome, guess: Guess): ...

    def adopt(self, source: "LocalSolver", outcome, guess: Guess):
        """``source``'s outcome in this solver's vector layout."""
        ...

    def duration_of(self, outcome) -> float: ...


@dataclass
class Optimum:
    """A distinct local optimum: its class (a, b) relative to the nearest, duration
    [s], cost, and which start found it."""

    winding: tuple[int, int]
    duration: float
    cost: float
    start: str
    status: str = "optimal"
    coarse_cost: float = float("nan")
    #: the fine mesh's outcome (for the planner), not serialised
    outcome: object = field(default=None, repr=False)
    guess: Guess | None = field(default=None, repr=False)
    #: its trajectory on the problem's mesh (the planner sets it, for the figures)
    trajectory: object = field(default=None, repr=False)
    #: the audit's verdict on that trajectory (``ok``, ``inaccurate``, ``violates-limits``;
    #: the plan itself is then refined to the tolerance, the other optima are not)
    verdict: str | None = None
    #: a mirror-symmetric problem's (:func:`armopt.searchspace.mirror`): the class of this optimum's
    #: mirror image, an optimum of the same cost that the search did not solve again
    mirror_class: tuple[int, int] | None = None

    def to_dict(self) -> dict:
        return {"class": list(self.winding), "duration": self.duration, "cost": self.cost, "start": self.start, "status": self.status,
                "verdict": self.verdict, "mirror_class": None if self.mirror_class is None else list(self.mirror_class)}


@dataclass
class SearchReport:
    mode: str
    reason: str | None
    starts_run: int
    converged: int
    optima: list  # of Optimum, best first, on the problem's mesh
    coarse_intervals: int
    time_s: float
    budget_exhausted: bool = False
    seed: int = 0
    outcomes: list = field(default_factory=list, repr=False)  # (guess, coarse outcome)
    #: the best and its rivals refined to the tolerance, when the best's cost moved
    #: in its refinement (planner._refined_best): class, cost on the problem's mesh, refined cost, intervals, status
    refined: list = field(default_factory=list)
    #: whether the problem is mirror-symmetric and one class of each mirror pair
    #: was screened (each optimum's ``mirror_class`` names the other)
    mirrored: bool = False
    #: with K starts beyond the default's: how many of ``outcomes``, from the
    #: first, are the default schedule's (None otherwise)
    core_starts: int | None = field(default=None, repr=False)

    @property
    def distinct(self) -> int:
        """The distinct optima found (converged on the problem's mesh; ``optima``
        also lists the refinements that failed, after them)."""
        return sum(o.status in SUCCESS for o in self.optima)

    def to_dict(self) -> dict:
        return {
            "mode": self.mode,
            "reason": self.reason,
            "seed": self.seed,
            "starts": self.starts_run,
            "default_starts": self.core_starts,
            "converged": self.converged,
            "distinct": self.distinct,
            "coarse_intervals": self.coarse_intervals,
            "time_s": self.time_s,
            "budget_exhausted": self.budget_exhausted,
            "optima": [o.to_dict() for o in self.optima],
            "refined": self.refined,
            "mirrored": self.mirrored,
        }


def _distinct(items, key_cost, key_class, rel: float):
    """Keep the first (cheapest) of each (class, cost within ``rel``) group."""
    keyed = sorted(((key_cost(item), i, key_class(item), item) for i, item in enumerate(items)), key=lambda k: (k[0], k[1]))
    kept, costs_of = [], {}  # the kept costs per class
    for cost, _, cls, item in keyed:
        costs = costs_of.setdefault(cls, [])
        if all(abs(cost - c) > rel * max(1.0, abs(c)) for c in costs):
            costs.append(cost)
            kept.append(item)
    return kept


def _full_rounds(defaults: SearchDefaults) -> tuple[int, ...]:
    """The hops of each round by default: the first, then ``defaults.rehop_rounds`` around the incumbents."""
    return (defaults.hop_from * defaults.hops,) + (defaults.rehop_from * defaults.rehops,) * defaults.rehop_rounds


def hop_count(starts: int | None, defaults: SearchDefaults = DEFAULTS) -> int:
    """How many of a search's starts are hops (all rounds): all of them by
    default, else a quarter of ``starts`` at most (none below 8 starts)."""
    full = sum(_full_rounds(defaults))
    if starts is None:
        return full
    return 0 if starts < 8 else min(full, int(starts) // 4)


def hop_rounds(starts: int | None, defaults: SearchDefaults = DEFAULTS) -> tuple[int, ...]:
    """The hops of each round, the first and then ``defaults.rehop_rounds``
    around the incumbents: by default 60, 24 and 24; for ``starts`` K,
    :func:`hop_count` shared out as the full rounds are (each later round its
    share rounded down, the first the rest, none more than its full count)."""
    full = _full_rounds(defaults)
    if starts is None:
        return full
    count, total = hop_count(starts, defaults), sum(full)
    later = [count * n // total if total else 0 for n in full[1:]]
    for i in range(len(later)):  # the first round's excess over its full count, if rounding gave it one
        extra = min(count - sum(later) - full[0], full[1 + i] - later[i])
        later[i] += max(0, extra)
    return (count - sum(later), *later)


def hop_guesses(problem: Problem, coarse: "LocalSolver", ran: list, seed: int, count: int, defaults: SearchDefaults = DEFAULTS,
                exact: bool = True, round_no: int = 1) -> list[Guess]:
    """``count`` seeded perturbations of the best ``defaults.hop_from`` distinct
    converged coarse optima of ``ran`` ((guess, outcome) pairs), shared out in
    turn: each one's trajectory, its duration scaled (a free window) and a
    random bump and wave added. With no converged optimum, random starts instead.
    Not ``exact``: at most ``defaults.hops`` a parent (fewer parents, fewer hops:
    elbow_obstacle_fixed has one, and spent 3.3 s of its 4.2 s on 80 hops of it).
    ``round_no`` 2 or more: a round around the incumbents, from the best
    ``defaults.rehop_from``, at most ``defaults.rehops`` a parent; the last of
    two or more such rounds (``defaults.class_round``) from the best of each
    of the cheapest classes. Each round draws random numbers of its own."""
    if count <= 0:
        return []
    later = round_no > 1
    n_parents, per_parent = (defaults.rehop_from, defaults.rehops) if later else (defaults.hop_from, defaults.hops)
    converged = _converged(ran)
    by_class = defaults.class_round and defaults.rehop_rounds >= 2 and round_no == 1 + defaults.rehop_rounds
    # the cheapest of each class and cost; in the class round of each class (rel inf: every cost is within the cheapest's)
    parents = _distinct(converged, key_cost=lambda go: go[1].f, key_class=lambda go: go[0].turns, rel=math.inf if by_class else 1e-4)[:n_parents]
    rng = np.random.default_rng([seed, 1] if round_no == 1 else [seed, 2] if round_no == 2 else [seed, 2, round_no])
    d = problem.duration
    if not parents:  # random starts instead (a later round only where K starts must run)
        if later and not exact:
            return []
        stream = seed + 1 if round_no == 1 else (seed, 3) if round_no == 2 else (seed, 3, round_no)
        return random_guesses(problem, count, stream, defaults, tag=f" of round {round_no}")
    bases = [coarse.trajectory_of(outcome, guess) for guess, outcome in parents]
    if not exact:
        count = min(count, per_parent * len(parents))
    hops = []
    for i in range(count):
        rank = i % len(parents)
        guess, base = parents[rank][0], bases[rank]
        duration = base.duration
        if d.free:
            duration = float(np.clip(duration * np.exp(rng.normal(0.0, defaults.hop_duration_spread)), *inner_window(d)))
        bump = tuple(float(v) for v in rng.normal(0.0, defaults.hop_spread, 2))
        wave = tuple(float(v) for v in rng.normal(0.0, defaults.hop_spread, 2))
        hop = f"hop {i // len(parents)}" + (f" of round {round_no}" if later else "")
        label = f"T={duration:.3g}s, class {_class_text(problem, guess.winding)}, {hop} from coarse optimum {rank}"
        hops.append(Guess(label, duration, tuple(guess.winding), bump, wave, base=base))
    return hops


def _class_text(problem: Problem, winding) -> str:
    turns = tuple(int(w - k) for w, k in zip(_winding(winding), base_winding(problem)))
    return f"{turns[0]:+d},{turns[1]:+d}"




def default_most(structured: list, late: list, defaults: SearchDefaults = DEFAULTS, direct: Guess | None = None) -> int:
    """The most starts the default schedule runs, given its structured and late
    starts: the local solve's guess, the structured, random and late ones, and
    every hop of the full rounds (fewer where a round has fewer parents).
    ``direct``: the local solve's guess, if known; it and the late starts that
    are the same motion as one before them run once (problems/horizontal.yaml:
    163, not 164), so a K of the count the report gives adds to the default's."""
    repeated = direct is not None and any(_same_motion(g, direct) for g in structured)
    first = list(structured) + ([direct] if direct is not None and not repeated else [])
    n_late = sum(not any(_same_motion(g, other) for other in first) for g in late)
    n_direct = 0 if repeated else 1
    return n_direct + len(structured) + defaults.random_starts + n_late + sum(_full_rounds(defaults))


def _screen(problem: Problem, coarse: LocalSolver, starts, workers: int, deadline: float, seed: int, defaults: SearchDefaults,
            rescue: LocalSolver | None = None, direct: Guess | None = None):
    """The screen: every start on ``coarse`` (with the local solve's first guess,
    ``direct``, by default), then the hops around its best optima, until ``deadline``
    [time.monotonic()]. ``rescue``: the same mesh on another solver, for the
    plain quintics that ``coarse`` did not converge. ``starts`` K at least
    :func:`default_most`: the default schedule, then the rest of the K (random
    starts, then a round of hops around the incumbents). Returns the (guess,
    outcome) pairs that ran, whether the deadline cut some off, and how many
    of the pairs, from the first, are the default schedule's (None if K
    replaced it)."""
    structured, late_all = structured_and_late(problem, defaults)
    beyond = starts is not None and int(starts) >= default_most(structured, late_all, defaults, direct)
    schedule_k = None if beyond else starts  # the count this schedule is cut to (None: the default's)
    rounds = hop_rounds(schedule_k, defaults)
    guesses = _global_starts(problem, None if schedule_k is None else int(schedule_k) - sum(rounds), seed, defaults, structured, late_all)
    if schedule_k is None and direct is not None and not any(_same_motion(g, direct) for g in guesses):
        guesses.insert(0, direct)
    # The late starts (late_guesses) run with the first round's hops, once that
    # round's parents are chosen: by default added there; of K starts, those
    # among them moved there (the same order as by default).
    if schedule_k is None:
        late = [g for g in late_all if not any(_same_motion(g, other) for other in guesses)]
    else:  # _global_starts put them right after the structured ones: cut out what of them the K took
        cut = min(len(guesses), len(structured) + len(late_all))
        late, guesses = guesses[len(structured):cut], guesses[:len(structured)] + guesses[cut:]
    outcomes = coarse.solve_guesses(guesses, workers, deadline)
    if rescue is not None:
        # fatrop is less sure-footed than IPOPT from a plain quintic: the basic
        # reach's class (-1, -2) fails on fatrop and reaches 103.40 on IPOPT
        # (105.07 once polished, the cheapest plan). The plain quintics of each
        # class at the problem's duration (a free one's guess) that fatrop did
        # not converge get a second try (at every screened duration it cost
        # free_duration_example 0.44 s, 12% of its search).
        own_duration = _durations(problem, 1)[0]
        again = [i for i, (g, o) in enumerate(zip(guesses, outcomes))
                 if o is not None and o.status not in SUCCESS and _plain(g) and g.duration == own_duration]
        for i, o in zip(again, rescue.solve_guesses([guesses[i] for i in again], workers, deadline)):
            if o is not None and o.status in SUCCESS:
                outcomes[i] = coarse.adopt(rescue, o, guesses[i])
    ran = [(g, o) for g, o in zip(guesses, outcomes) if o is not None]

    def screen(batch) -> int:
        """Run ``batch`` while the budget lasts, its finished starts added to ``ran``; its size."""
        if batch and time.monotonic() < deadline:
            ran.extend((g, o) for g, o in zip(batch, coarse.solve_guesses(batch, workers, deadline)) if o is not None)
        return len(batch)

    # Basin-hopping: perturb the best distinct coarse optima and screen again,
    # then the best few of all (the incumbents, hops' finds among them), then
    # the best of each of the cheapest classes (hop_guesses).
    hopped = 0
    for round_no, count in enumerate(rounds, start=1):
        batch = hop_guesses(problem, coarse, ran, seed, count, defaults, exact=schedule_k is not None, round_no=round_no)
        hopped += screen(batch + late if round_no == 1 else batch)
    planned = len(guesses) + hopped
    if not beyond:
        return ran, len(ran) < planned, None
    core = len(ran)
    # The rest of the K: random starts, then a round around the incumbents of all
    # (made once the random ones have run: the hops see their finds).
    more = int(starts) - core
    hops = more // 4
    planned += screen(random_guesses(problem, more - hops, (seed, 4), defaults, tag=" beyond the default"))
    planned += screen(hop_guesses(problem, coarse, ran, seed, hops, defaults, exact=True, round_no=2 + defaults.rehop_rounds))
    return ran, len(ran) < planned, core


def global_search(
    problem: Problem,
    coarse: LocalSolver,
    fine: LocalSolver,
    starts: int | None = None,
    *,
    workers: int = 1,
    budget_s: float = DEFAULTS.budget_s,
    seed: int = 0,
    reason: str | None = None,
    defaults: SearchDefaults = DEFAULTS,
    screened: "SearchReport | None" = None,
    rescue: LocalSolver | None = None,
) -> SearchReport:
    """Screen the starts on ``coarse`` (``starts`` of them exactly, hops included,
    if given), refine the best distinct ones on ``fine``. ``screened``: an
    earlier report of the same problem whose screen is reused, only the
    refinement runs again (the planner's fallback from fatrop to IPOPT)."""
    started = time.perf_counter()
    k0 = np.array(base_winding(problem))
    direct = candidate_guesses(problem, 1)[0]
    if screened is not None:
        ran, exhausted, core = list(screened.outcomes), screened.budget_exhausted, screened.core_starts
    else:
        ran, exhausted, core = _screen(problem, coarse, starts, workers, time.monotonic() + budget_s, seed, defaults, rescue, direct)
    converged = _converged(ran)
    chosen = _to_refine(converged, defaults)
    if core is not None:
        # K beyond the default's: what the default would refine is refined too,
        # so that more starts lose none of its optima (the extra ones' cheap
        # coarse optima would crowd it: --starts 500 lost free_duration_example's best)
        default_chosen = _to_refine(_converged(ran[:core]), defaults)
        chosen += [go for go in default_chosen if not any(go is other for other in chosen)]
    # The local solve's own first guess too (about one local solve more): the
    # search is never worse than a local solve. Measured on the goal map
    # without it: 50 of 634 goals costlier than the local solve. It is
    # screened with the others and polished from its coarse optimum; from the
    # guess itself on the problem's mesh if it did not converge there (a long
    # solve, so it goes first: obstacle_mars_free, 626 iterations).
    pairs = [(guess, outcome, guess.label) for guess, outcome in chosen]
    if not any(_same_motion(guess, direct) for guess, _ in chosen):
        screened_direct = [(g, o) for g, o in ran if _same_motion(g, direct) and o.status in SUCCESS]
        guess, outcome = screened_direct[0] if screened_direct else (direct, None)
        pairs.insert(0, (guess, outcome, f"{guess.label} (the local solve's guess)"))
    # Each polished on the problem's mesh, in parallel (one fine solve each).
    polished = fine.polish(coarse, [(guess, outcome) for guess, outcome, _ in pairs], workers)
    optima = []
    for (guess, outcome, label), refined in zip(pairs, polished):
        optima.append(
            Optimum(
                tuple(int(v) for v in np.array(guess.turns) - k0),
                fine.duration_of(refined),
                refined.f,
                label,
                refined.status,
                outcome.f if outcome is not None else float("nan"),
                refined,
                guess,
            )
        )
    good = [o for o in optima if o.status in SUCCESS and math.isfinite(o.cost)]
    rest = [o for o in optima if not any(o is g for g in good)]  # by identity: an Optimum holds arrays
    good = _distinct(good, key_cost=lambda o: o.cost, key_class=lambda o: o.winding, rel=defaults.distinct_rel)
    m = _mirror_used(problem, defaults)
    if m is not None:  # each optimum's mirror image, in classes relative to the base k0 as its own
        for o in optima:
            o.mirror_class = tuple(int(v) for v in np.array(_twin(m, np.array(o.winding) + k0)) - k0)
    return SearchReport(
        mode="global",
        reason=reason,
        starts_run=len(ran),
        converged=len(converged),
        optima=good + rest,
        coarse_intervals=coarse.intervals,
        time_s=time.perf_counter() - started,
        budget_exhausted=exhausted,
        seed=seed,
        outcomes=ran,
        mirrored=m is not None,
        core_starts=core,
    )


def _converged(pairs: list) -> list:
    """The (guess, outcome) pairs (the same tuples) whose coarse solve converged to a finite cost."""
    return [go for go in pairs if go[1].status in SUCCESS and math.isfinite(go[1].f)]


def _to_refine(converged: list, defaults: SearchDefaults) -> list:
    """The converged (guess, outcome) pairs to refine: the cheapest of each class
    and cost, the best ``defaults.refine`` and any within ``defaults.refine_within``
    of the best, at most twice ``defaults.refine``."""
    pool = _distinct(converged, key_cost=lambda go: go[1].f, key_class=lambda go: go[0].turns, rel=1e-4)
    if not pool:
        return []
    best = pool[0][1].f
    chosen = [go for i, go in enumerate(pool) if i < defaults.refine or go[1].f <= best * (1 + defaults.refine_within) + 1e-12]
    return chosen[: 2 * defaults.refine]
