r"""Phases: via points and goal sequences as one collocation NLP (docs/phases.md).

A problem with ``via`` points, or with a sequence of ``goals``, is split into
phases at those points (its *junctions*). Each phase is its own run of mesh
intervals of the one NLP; state and torque stay continuous at a junction,
because the node there belongs to both phases, as every node belongs to two
intervals. A junction is a node constraint:

- the end effector at the point: ``fk(q_n) = (x, y)``;
- optionally its velocity there: ``J(q_n) qd_n = v``, and the elbow branch:
  ``sign * sin(q2 - q1) >= 0`` at the node;
- a goal of a sequence is reached at rest (``qd_n = 0``); with a ``dwell`` (or
  ``hold``) also with zero acceleration, so the torque is the holding torque
  ``S^-1 G(q)`` on both sides, and the arm rests there for ``dwell`` seconds:
  that rest is inserted into the plan after the solve (its effort is
  ``dwell |S^-1 G(q)|^2``, a constant).

When every phase's duration is known (a fixed duration and every via time
given, or a sequence of fixed segments), the phases share one fixed horizon
whose mesh puts a node at each junction's time. Otherwise each phase has its
own duration variable ``T_i`` (the free-duration ``T`` of :mod:`armopt.nlp`,
no longer tied across the junction), with ``h_k = T_i / n_i`` on its ``n_i``
intervals, and linear rows hold a given via time, ``sum_{i <= j} T_i = t_j``,
and the whole duration, ``sum_i T_i = T`` or ``T_min <= sum_i T_i <= T_max``;
the time price is ``cost.time * sum_i T_i``. A problem without via points or
goals never reaches this module: its NLP is built exactly as before.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from . import dynamics
from .problem import Problem
from .searchspace import Guess

ELBOW_SIGN = {"positive": 1, "negative": -1, None: 0}
#: a free phase is at least this fraction of the shortest whole duration, split evenly
MIN_PHASE_FRACTION = 0.01
#: the most RK4 steps of one phase's open-loop replay
MAX_REPLAY_STEPS = 20000
#: junction data in the NLP parameters: x, y [m], vx, vy [m/s], time [s]
JUNCTION_PARAMETERS = 5


@dataclass(frozen=True)
class Junction:
    """What shapes the NLP at one junction (part of :class:`armopt.nlp.Structure`)."""

    node: int  # the mesh node (1 .. N - 1) where the phase ends
    timed: bool = False  # its time is given and the phases' durations are variables: a row holds it
    velocity: bool = False  # the end-effector velocity is given there
    elbow: int = 0  # +1 / -1: the elbow branch, sign of sin(q2 - q1); 0: either
    rest: bool = False  # at rest there (a goal of a sequence)
    hold: bool = False  # zero acceleration there too: the torque is the holding torque


@dataclass(frozen=True)
class Target:
    """One junction's data: the point [m], its velocity [m/s] or None, the elbow
    sign, rest and hold, the given time [s] or None, and the dwell [s] after it."""

    xy: tuple
    velocity: tuple | None
    elbow: int
    rest: bool
    hold: bool
    time: float | None
    dwell: float
    key: str


def active(problem: Problem) -> bool:
    """Whether ``problem`` has phases (via points or a sequence of goals)."""
    return bool(problem.via) or bool(problem.goals)


def targets(problem: Problem) -> list[Target]:
    """The junctions' data in order: the via points, or every goal of a sequence but the last."""
    if problem.via:
        return [
            Target(v.xy, v.velocity, ELBOW_SIGN[v.elbow], False, False, v.time, 0.0, f"via[{i}]")
            for i, v in enumerate(problem.via)
        ]
    return [
        Target(s.endpoint.xy, None, ELBOW_SIGN[s.endpoint.elbow], True, s.endpoint.hold, None, s.dwell, f"goals[{i}]")
        for i, s in enumerate(problem.goals[:-1])
    ]


def final_dwell(problem: Problem) -> float:
    return problem.goals[-1].dwell if problem.goals else 0.0


def dwells(problem: Problem) -> np.ndarray:
    """The rest [s] after each junction and after the last goal, shape (junctions + 1,)."""
    return np.array([t.dwell for t in targets(problem)] + [final_dwell(problem)])


def motion_duration(problem: Problem) -> tuple[float, float, float]:
    """(min, max, guess) [s] of the moving time: the whole duration less the dwells."""
    rest = float(dwells(problem).sum())
    d = problem.duration
    if not d.free:
        return d.value - rest, d.value - rest, d.value - rest
    return d.min - rest, d.max - rest, d.guess - rest


def windows(problem: Problem) -> list[tuple[float, float]]:
    """Each phase's duration bounds [s] (equal where it is fixed)."""
    if problem.goals:
        return [(s.duration.min, s.duration.max) if s.duration.free else (s.duration.value,) * 2 for s in problem.goals]
    low, high, _ = motion_duration(problem)
    times = [t.time for t in targets(problem)]
    anchors = [0.0] + times + [None if problem.duration.free else high]
    out = []
    floor = MIN_PHASE_FRACTION * low / (len(times) + 1)
    for a, b in zip(anchors[:-1], anchors[1:]):
        out.append((b - a,) * 2 if a is not None and b is not None else (floor, high))
    return out


def free_phases(problem: Problem) -> bool:
    """Whether the phases' durations are variables (else all are known)."""
    return any(low != high for low, high in windows(problem))


def phase_durations(problem: Problem, total: float | None = None) -> np.ndarray:
    """A guess of each phase's duration [s] for a whole duration ``total`` (default
    the problem's own guess, dwells included). Given via times are kept; free ones
    are spread by the end-effector distance between their neighbours; a sequence's
    free segments share what the fixed ones leave."""
    rest = float(dwells(problem).sum())
    low, high, guess = motion_duration(problem)
    motion = guess if total is None else float(np.clip(total - rest, low, high))
    bounds = windows(problem)
    if problem.goals:
        base = np.array([s.duration.guess if s.duration.free else s.duration.value for s in problem.goals])
        free = np.array([lo != hi for lo, hi in bounds])
        if free.any():
            left = motion - base[~free].sum()
            scale = left / base[free].sum() if left > 0 else 1.0
            base[free] = np.clip(base[free] * scale, [b[0] for b, f in zip(bounds, free) if f], [b[1] for b, f in zip(bounds, free) if f])
        return base
    arm = problem.arm
    points = [arm.fk(problem.start.q)] + [np.array(t.xy) for t in targets(problem)] + [arm.fk(problem.goal.q)]
    distance = np.concatenate([[0.0], np.cumsum([np.hypot(*(b - a)) for a, b in zip(points[:-1], points[1:])])])
    times = [0.0] + [t.time for t in targets(problem)] + [None]
    given = [t for t in times[1:-1] if t is not None]
    end = motion if not given else max(motion, min(high, 1.25 * given[-1]))
    times[-1] = end
    anchored = [i for i, t in enumerate(times) if t is not None]
    for a, b in zip(anchored[:-1], anchored[1:]):
        for i in range(a + 1, b):
            span = distance[b] - distance[a]
            share = (distance[i] - distance[a]) / span if span > 0 else (i - a) / (b - a)
            times[i] = times[a] + share * (times[b] - times[a])
    return np.diff(np.array(times, dtype=float))


def intervals(problem: Problem) -> list[int]:
    """Each phase's intervals: ``transcription.intervals`` shared by the phases'
    guessed durations, at least 2 each (or as refinement set them)."""
    if problem.transcription.phase_intervals is not None:
        return list(problem.transcription.phase_intervals)
    N = problem.transcription.intervals
    shares = phase_durations(problem)
    counts = np.maximum(2, np.round(N * shares / shares.sum()).astype(int))
    while counts.sum() > N:
        counts[np.argmax(counts)] -= 1
    while counts.sum() < N:
        counts[np.argmax(shares / counts)] += 1
    return [int(c) for c in counts]


def structure(problem: Problem, base):
    """``base`` (an :class:`armopt.nlp.Structure`) with the problem's junctions."""
    counts = intervals(problem)
    nodes = np.cumsum(counts)[:-1]
    free = free_phases(problem)
    junctions = tuple(
        Junction(node=int(n), timed=free and t.time is not None, velocity=t.velocity is not None, elbow=t.elbow, rest=t.rest, hold=t.hold)
        for n, t in zip(nodes, targets(problem))
    )
    total = "" if (not free or problem.goals) else ("free" if problem.duration.free else "fixed")
    # ipopt: the junction rows are not stage-wise, which fatrop needs.
    return replace(base, free_duration=free, phases=True, junctions=junctions, phase_total=total, solver="ipopt")


def phase_starts(structure) -> list[int]:
    """The first interval of each phase."""
    return [0] + [j.node for j in structure.junctions]


def phase_of_intervals(structure) -> np.ndarray:
    """Each interval's phase, shape (N,)."""
    phase = np.zeros(structure.intervals, dtype=int)
    for j in structure.junctions:
        phase[j.node :] += 1
    return phase


# ---------------------------------------------------------------------- the NLP's rows (called by armopt.nlp)
def nlp_rows(structure, layout, V, s_last, P, x_offset: int, T_offset: int | None):
    """The junction rows and the whole moving time: ``(rows, lower, upper, total)``.

    ``V``: the stages' variables (one column per stage), ``s_last`` the final
    stage state, ``P`` the NLP parameters; ``x_offset``, ``T_offset``: where the
    node state and the phase duration sit in a stage state.
    """
    arm = P[layout.slices["arm"]]
    data = ca.reshape(P[layout.slices["junctions"]], JUNCTION_PARAMETERS, len(structure.junctions))
    q, qd, p = ca.SX.sym("q", 2), ca.SX.sym("qd", 2), ca.SX.sym("p", len(dynamics.PARAMETER_NAMES))
    point = ca.Function("junction", [q, qd, p], [dynamics.fk(q, p), dynamics.ee_velocity(q, qd, p), ca.sin(q[1] - q[0])])
    rows, lower, upper = [], [], []
    if T_offset is not None:
        durations = [V[T_offset, k] for k in phase_starts(structure)]
        elapsed = [sum(durations[: i + 1]) for i in range(len(durations))]
        total = elapsed[-1]
    else:
        total = None
    for j, junction in enumerate(structure.junctions):
        x = V[x_offset : x_offset + 4, junction.node]
        xy, velocity, sine = point(x[:2], x[2:], arm)
        rows.append(xy - data[0:2, j])
        lower += [0.0, 0.0]
        upper += [0.0, 0.0]
        if junction.velocity:
            rows.append(velocity - data[2:4, j])
            lower += [0.0, 0.0]
            upper += [0.0, 0.0]
        if junction.elbow:
            rows.append(junction.elbow * sine)
            lower.append(0.0)
            upper.append(np.inf)
        if junction.timed:
            rows.append(elapsed[j] - data[4, j])
            lower.append(0.0)
            upper.append(0.0)
    if structure.phase_total:
        bounds = P[layout.slices["phase_total"]]
        if structure.phase_total == "fixed":
            rows.append(total - bounds[0])
            lower.append(0.0)
            upper.append(0.0)
        else:
            rows += [total - bounds[0], bounds[1] - total]
            lower += [0.0, 0.0]
            upper += [np.inf, np.inf]
    return ca.vertcat(*rows), np.array(lower), np.array(upper), total


# ---------------------------------------------------------------------- the planner's data (called by armopt.planner)
def parameters(built, problem: Problem, p: np.ndarray) -> np.ndarray:
    """``p`` with the junctions' data, the phases' mesh and the moving time."""
    layout = built.parameters
    structure = built.structure
    counts = np.diff(phase_starts(structure) + [structure.intervals])
    phase = phase_of_intervals(structure)
    p = np.array(p, dtype=float)
    data = np.zeros((len(structure.junctions), JUNCTION_PARAMETERS))
    for j, target in enumerate(targets(problem)):
        data[j, :2] = target.xy
        data[j, 2:4] = target.velocity if target.velocity is not None else (0.0, 0.0)
        data[j, 4] = target.time if target.time is not None else 0.0
    p[layout.slices["junctions"]] = data.ravel()  # junction-major: the NLP reshapes it column by column
    low, high, _ = motion_duration(problem)
    p[layout.slices["phase_total"]] = (low, high)
    p[layout.slices["dwells"]] = dwells(problem)
    fractions = phase_mesh(problem, structure)
    if structure.free_duration:
        mesh = fractions  # each phase's intervals share its own duration
    else:
        durations = np.array([w[0] for w in windows(problem)])
        mesh = durations[phase] * fractions / durations.sum()
        p[layout.slices["duration"]] = durations.sum()
    p[layout.slices["mesh"]] = mesh
    return p


def phase_mesh(problem: Problem, structure) -> np.ndarray:
    """Each interval's fraction of its phase's duration, shape (N,): uniform in each
    phase, or as refinement moved them."""
    tr = problem.transcription
    if tr.phase_intervals is not None and tr.mesh is not None and len(tr.mesh) == structure.intervals:
        return np.asarray(tr.mesh, dtype=float)
    counts = np.diff(phase_starts(structure) + [structure.intervals])
    return 1.0 / counts[phase_of_intervals(structure)]


def bounds(built, problem: Problem, lbx: np.ndarray, ubx: np.ndarray) -> None:
    """Each phase's duration bounds; rest and hold at the junctions (in place)."""
    structure = built.structure
    if structure.free_duration:
        phase = phase_of_intervals(structure)
        window = np.array(windows(problem))
        T = built.index["T"][:, 0]
        lbx[T], ubx[T] = window[phase, 0], window[phase, 1]
        lbx[built.last["T"]], ubx[built.last["T"]] = window[-1]
    explicit = structure.dynamics == "explicit"
    for junction, target in zip(structure.junctions, targets(problem)):
        n = junction.node
        if junction.rest:
            velocity = built.index["x"][n][2:]
            lbx[velocity] = ubx[velocity] = 0.0
        if junction.hold:
            if structure.method == "radau":  # the last Radau point of the phase's last interval is the node
                idx = built.index[f"U{structure.degree}" if explicit else f"A{structure.degree}"][n - 1]
            else:
                idx = built.index["u" if explicit else "a"][n]
            value = problem.arm.gravity_torques(problem.arm.ik(target.xy, "positive" if target.elbow >= 0 else "negative")) if explicit else 0.0
            lbx[idx] = ubx[idx] = value


@dataclass(frozen=True)
class PhaseGuess(Guess):
    """A guess through the junctions whose phase ``segment`` turns both joints one
    more time round by ``turn`` (+1 anticlockwise, -1 clockwise; 0: none)."""

    segment: int = 0
    turn: int = 0


def candidate_guesses(problem: Problem, starts: int | None = None) -> list:
    """The local solve's guesses for a sequence, at most ``starts`` (default: the
    first two and the phases' turns): the nearest class and the whole motion one
    turn the other way (at the duration guess), then each segment alone swung one
    turn either way (a segment's own swing may be far cheaper, and a rest decouples
    the segments), then the plain local solve's other durations. With via points,
    the plain local solve's guesses."""
    from .searchspace import base_winding, candidate_guesses as plain, default_starts

    if not problem.goals:
        # via points: a phase swung a whole turn between two points cost 5x to 9x
        # more on problems/via_point.yaml, for 35x the solve time: the plain guesses
        return plain(problem, starts)
    base = plain(problem, max(2, default_starts(problem)))
    k0 = base_winding(problem)
    phases = len(targets(problem)) + 1
    first = [g for g in base if g.duration == base[0].duration][:2]
    whole = {g.turns for g in first}  # the last phase turned is the whole motion turned
    variants = [
        PhaseGuess(f"{base[0].label}, phase {i + 1} turn {turn:+d}", base[0].duration, (k0[0] + turn, k0[1] + turn), segment=i, turn=turn)
        for i in range(phases) for turn in (+1, -1)
        if not (i == phases - 1 and (k0[0] + turn, k0[1] + turn) in whole)
    ]
    ordered = first + variants + [g for g in base if g not in first]
    return ordered[: len(first) + len(variants) if starts is None else max(1, int(starts))]


def _junction_configurations(problem: Problem, final_q: np.ndarray, guess=None) -> list[np.ndarray]:
    """Angles at the start, each junction and the end for a guess: each junction's
    IK branch (either, where the elbow is free: the nearer), turned to lie nearest the
    previous; after a :class:`PhaseGuess`'s phase, one more turn its way."""
    arm = problem.arm
    chain = [np.array(problem.start.q, dtype=float)]
    for j, target in enumerate(targets(problem)):
        branches = ["positive", "negative"] if target.elbow == 0 else ["positive" if target.elbow > 0 else "negative"]
        options = []
        for branch in branches:
            q = np.array(arm.ik(target.xy, branch), dtype=float)
            q += 2 * np.pi * np.round((chain[-1] - q) / (2 * np.pi))
            options.append(q)
        q = min(options, key=lambda q: float(np.abs(q - chain[-1]).sum()))
        if isinstance(guess, PhaseGuess) and guess.segment == j:
            q = q + 2 * np.pi * guess.turn
        chain.append(q)
    chain.append(np.array(final_q, dtype=float))
    return chain


def guess_motion(problem: Problem, guess, durations: np.ndarray):
    """The guess through the junctions: a quintic per phase (zero accelerations at
    the ends) through each junction's configuration, at rest at a goal, with the
    given end-effector velocity at a via point, else the chord's rate. Returns
    ``sample(t)`` -> (states (n, 4), accelerations (n, 2), motor torques (n, 2))."""
    from .searchspace import _quintic, goal_state

    arm = problem.arm
    goal = goal_state(problem, guess.winding)
    chain = _junction_configurations(problem, goal[:2], guess)
    times = np.concatenate([[0.0], np.cumsum(durations)])
    rates = [np.array(problem.start.velocity, dtype=float)]
    for j, target in enumerate(targets(problem)):
        i = j + 1
        if target.rest:
            rates.append(np.zeros(2))
        elif target.velocity is not None:
            rates.append(np.linalg.lstsq(arm.jacobian(chain[i]), np.array(target.velocity), rcond=1e-6)[0])
        else:
            rates.append((chain[i + 1] - chain[i - 1]) / (times[i + 1] - times[i - 1]))
    rates.append(goal[2:])
    S_inv = np.linalg.inv(arm.actuation_matrix)

    def sample(t):
        t = np.clip(np.asarray(t, dtype=float), 0.0, times[-1])
        phase = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(durations) - 1)
        q, qd, qdd = np.zeros((len(t), 2)), np.zeros((len(t), 2)), np.zeros((len(t), 2))
        for i in range(len(durations)):
            rows = phase == i
            if rows.any():
                q[rows], qd[rows], qdd[rows] = _quintic(chain[i], rates[i], chain[i + 1], rates[i + 1], durations[i], t[rows] - times[i])
        u = np.asarray(dynamics.generalized_forces(q.T, qd.T, qdd.T, arm.parameters)).T
        return np.hstack([q, qd]), qdd, u @ S_inv.T

    return sample


def initial_vector(built, problem: Problem, guess) -> np.ndarray:
    """The guess on the NLP's blocks, each phase's duration set."""
    structure = built.structure
    durations = phase_durations(problem, guess.duration) if structure.free_duration else np.array([w[0] for w in windows(problem)])
    return _vector(built, problem, guess_motion(problem, guess, durations), durations)


def _vector(built, problem: Problem, sample, durations: np.ndarray) -> np.ndarray:
    """A motion ``sample(t)`` on the NLP's time axis (no dwells) on the NLP's
    blocks (:func:`armopt.layout.initial_vector` on the mesh these phase
    ``durations`` [s] make), each phase's duration variable set."""
    structure = built.structure
    phase = phase_of_intervals(structure)
    mesh = durations[phase] * phase_mesh(problem, structure) / durations.sum()
    x0 = built.initial_vector(sample, float(durations.sum()), mesh, problem)
    if structure.free_duration:
        x0[built.index["T"][:, 0]] = durations[phase]
        x0[built.last["T"]] = durations[-1]
    return x0


def warm_vector(built, problem: Problem, previous) -> np.ndarray:
    """``previous`` (a plan of the same phases on another mesh) on ``built``'s blocks:
    its own polynomials, the dwells taken out of its time axis."""
    _, spans = junction_breaks(previous)
    starts = np.array([previous.t[first] for first, _ in spans])
    durations = np.array([previous.t[last] - previous.t[first] for first, last in spans])
    nlp_starts = np.concatenate([[0.0], np.cumsum(durations)])
    trajectory = previous.trajectory

    def sample(t):
        t = np.clip(np.asarray(t, dtype=float), 0.0, nlp_starts[-1])
        phase = np.clip(np.searchsorted(nlp_starts, t, side="right") - 1, 0, len(durations) - 1)
        on_plan = t - nlp_starts[phase] + starts[phase]
        return trajectory.state(on_plan), trajectory.state_rate(on_plan)[:, 2:], trajectory.torque(on_plan)

    return _vector(built, problem, sample, durations)


def refine(problem: Problem, plan, rounds: int = 4):
    """The plan on meshes refined phase by phase until every interval meets
    ``transcription.tolerance`` (as :func:`armopt.refine.refine` does for one
    phase): each phase's points are redistributed by its own intervals' local
    errors, so the junctions stay nodes. Returns the last converged plan."""
    import time

    from .clearance import clear_densely
    from .localsolve import built_for, capped_structure, structure_of
    from .plan import make_plan
    from .run import SUCCESS, run
    from .refine import REFINE_MAX_WALL_S, _turns, local_order, next_mesh
    from .searchspace import Guess

    if not plan.converged or plan.audit is None:
        return plan
    tr = problem.transcription
    started = time.perf_counter()
    order = local_order(tr.method, tr.degree)
    cap = tr.interval_cap
    history = [{"intervals": plan.intervals, "local_error": plan.audit.local_error, "status": plan.status, "cost": plan.cost}]
    current, stopped = plan, f"{rounds} re-solves ran out"
    for _ in range(rounds):
        if current.audit.accurate or current.audit.violated:
            break
        structure = current.structure
        counts = np.diff(phase_starts(structure) + [structure.intervals])
        fractions = phase_mesh(current.problem, structure)
        _, spans = junction_breaks(current)
        errors = current.audit.local_errors
        meshes = []
        for i, (first, last) in enumerate(spans):
            own = slice(phase_starts(structure)[i], phase_starts(structure)[i] + counts[i])
            share = max(int(counts[i]), int(cap * counts[i] / structure.intervals))
            meshes.append(next_mesh(fractions[own], errors[first:last], tr.tolerance, order, share, int(counts[i])))
        meshed_tr = replace(tr, intervals=int(sum(len(m) for m in meshes)), mesh=tuple(float(f) for m in meshes for f in m),
                            phase_intervals=tuple(len(m) for m in meshes))
        meshed = problem.with_changes(transcription=meshed_tr)
        fresh = structure_of(meshed)
        structure = replace(current.structure, intervals=fresh.intervals, junctions=fresh.junctions)  # phases stays on
        # Each round builds, so each is bounded in wall time, as a new count is in
        # refine.refine (a sequence's round was bounded only by a solve's 120 s).
        built, build_time = built_for(capped_structure(structure, None, REFINE_MAX_WALL_S), problem)
        lbx, ubx = built.bounds(meshed)
        winding = _turns(current, problem)
        margins = None if current.obstacle_margins is None else np.array(current.obstacle_margins)
        p = built.pack(meshed, winding, current.duration, margins)
        outcome = run(built, p, lbx, ubx, warm_vector(built, meshed, current))
        guess = Guess(current.best_start, current.duration, winding)
        solve_time = outcome.solve_time_s
        if problem.obstacles and outcome.status in SUCCESS:
            outcome, margins, extra = clear_densely(built, meshed, guess, outcome, lbx, ubx)
            solve_time += extra
        raw_starts = [replace(s, cost=s.cost - rest_cost(problem)) for s in current.starts]  # finish adds it again
        candidate = make_plan(built, meshed, outcome, guess, build_time, solve_time, raw_starts, current.fallback)
        candidate.structure = structure  # not the cap's: the same layout, and what a warm start compares
        candidate.obstacle_margins = None if margins is None else np.asarray(margins).tolist()
        candidate.search = current.search
        history.append({"intervals": candidate.intervals, "local_error": candidate.audit.local_error if candidate.audit else None,
                        "status": candidate.status, "cost": candidate.cost})
        if not candidate.converged or candidate.audit is None:
            stopped = f"the re-solve on {candidate.intervals} intervals did not converge ({candidate.status})"
            break
        stalled = candidate.intervals == current.intervals and candidate.audit.local_error >= 0.9 * current.audit.local_error
        current = candidate
        if stalled:
            stopped = f"the error stalled at {current.intervals} intervals (cap {cap}, transcription.max_intervals)"
            break
    if not current.audit.accurate:
        current.warnings.append(f"mesh refinement stopped at {current.intervals} intervals: {stopped}")
    current.refinement = {"tolerance": tr.tolerance, "max_intervals": cap, "meshes": history, "phases": True,
                          "time_s": time.perf_counter() - started}
    if current is not plan:
        current.build_time_s += plan.build_time_s
        current.solve_time_s += plan.solve_time_s
        current.iterations += plan.iterations
    return current


def held_durations(built, x0: np.ndarray) -> np.ndarray:
    """The phases' durations of ``x0`` at every duration variable (a start holds them first)."""
    return x0[np.concatenate([built.index["T"].ravel(), built.last["T"]])]


def moving_time(built, x: np.ndarray) -> float:
    """The NLP's moving time [s] of solution ``x``: the phases' durations summed."""
    if not built.structure.free_duration:
        return None
    T = built.index["T"][:, 0]
    return float(sum(x[T[k]] for k in phase_starts(built.structure)))


def duration(built, problem: Problem, x: np.ndarray) -> float:
    """The plan's duration [s]: the moving time and the dwells."""
    if not built.structure.free_duration:
        return float(problem.duration.value)
    return moving_time(built, x) + float(dwells(problem).sum())


def trajectory(built, x: np.ndarray, p: np.ndarray, x_coeffs: np.ndarray, u_coeffs: np.ndarray):
    """The plan's polynomials: each interval's step from its phase's duration, and
    a constant piece (at rest, holding torque) inserted for each dwell."""
    from .trajectory import PiecewisePolynomial, Trajectory

    layout = built.parameters
    structure = built.structure
    mesh = layout.mesh(p)
    if structure.free_duration:
        steps = x[built.index["T"][:, 0]] * mesh
    else:
        steps = float(p[layout.slices["duration"]][0]) * mesh
    rest = p[layout.slices["dwells"]]
    ends = [j.node for j in structure.junctions] + [structure.intervals]
    pieces_x, pieces_u, widths = [], [], []
    start = 0
    for end, dwell in zip(ends, rest):
        pieces_x.append(x_coeffs[start:end])
        pieces_u.append(u_coeffs[start:end])
        widths.append(steps[start:end])
        if dwell > 0:
            # the state and torque at s = 1 of the phase's last interval: at rest, the holding torque
            node_x = x_coeffs[end - 1].sum(axis=0)
            node_x[2:] = 0.0
            node_u = u_coeffs[end - 1].sum(axis=0)
            held_x = np.zeros((1,) + x_coeffs.shape[1:])
            held_x[0, 0] = node_x
            held_u = np.zeros((1,) + u_coeffs.shape[1:])
            held_u[0, 0] = node_u
            pieces_x.append(held_x)
            pieces_u.append(held_u)
            widths.append(np.array([dwell]))
        start = end
    breaks = np.concatenate([[0.0], np.cumsum(np.concatenate(widths))])
    return Trajectory(PiecewisePolynomial(breaks, np.concatenate(pieces_x)), PiecewisePolynomial(breaks, np.concatenate(pieces_u)))


def junction_breaks(plan) -> tuple[list[int], list[tuple[int, int]]]:
    """Indices into ``plan.t`` of each junction's arrival, and of each phase's (start, arrival)."""
    structure = plan.structure
    rest = list(dwells(plan.problem))
    arrivals, spans, shift, start = [], [], 0, 0
    ends = [j.node for j in structure.junctions] + [structure.intervals]
    for end, dwell in zip(ends, rest):
        spans.append((start + shift, end + shift))
        arrivals.append(end + shift)
        if dwell > 0:
            shift += 1
        start = end
    return arrivals[:-1], spans


def rest_cost(problem: Problem) -> float:
    """What the rests add to the objective: ``effort * sum dwell |S^-1 G(q)|^2 + time * sum dwell``,
    at each goal's configuration (the holding torque there)."""
    arm = problem.arm
    total = 0.0
    for stop in problem.goals:
        if stop.dwell > 0:
            tau = arm.gravity_torques(stop.endpoint.q)
            total += problem.cost.effort * stop.dwell * float(tau @ tau) + problem.cost.time * stop.dwell
    return total


def finish(plan, built, x: np.ndarray, p: np.ndarray) -> None:
    """Add the dwells' effort to the plan's effort and cost, and record where each
    junction was passed and each segment ran (``plan.phases``, for summary.json)."""
    if not np.all(np.isfinite(x)):  # a failed solve's iterate: nothing to report
        return
    problem = plan.problem
    trajectory = plan.trajectory
    rest = dwells(problem)
    arrivals, spans = junction_breaks(plan)
    breaks = plan.t
    # each dwell's effort: at rest, the holding torque held for the dwell
    held = np.array([dwell * float(np.sum(trajectory.torque([breaks[end] + dwell / 2])[0] ** 2)) if dwell > 0 else 0.0
                     for (_, end), dwell in zip(spans, rest)])
    plan.intervals = len(plan.t) - 1  # each rest is an interval of the plan too
    plan.effort += float(held.sum())
    plan.cost += problem.cost.effort * float(held.sum()) + problem.cost.time * float(rest.sum())
    # the starts' costs are the NLP's objective: the rests add the same to each
    plan.starts = [replace(s, cost=s.cost + rest_cost(problem)) for s in plan.starts]
    passed = []
    for target, arrival in zip(targets(problem), arrivals):
        t = float(breaks[arrival])
        state = trajectory.state([t])[0]
        tip = problem.arm.fk(state[:2])
        entry = {"point": target.key, "xy": list(target.xy), "time_s": t, "requested_time_s": target.time,
                 "miss_m": float(np.hypot(*(tip - np.array(target.xy))))}
        if target.velocity is not None:
            entry["velocity"] = list(target.velocity)
            entry["velocity_miss_m_s"] = float(np.hypot(*(problem.arm.jacobian(state[:2]) @ state[2:] - np.array(target.velocity))))
        passed.append(entry)
    plan.phases = {"via": passed} if problem.via else {"goals": passed}
    if problem.goals:
        # each segment's share of the objective: its intervals' own quadrature of the effort, its dwell, its time
        stage_efforts = np.asarray(built.stage_efforts(x, p)).ravel()
        starts = phase_starts(built.structure) + [built.structure.intervals]
        segments = []
        for i, ((first, last), dwell) in enumerate(zip(spans, rest)):
            t0, t1 = float(breaks[first]), float(breaks[last])
            effort = float(stage_efforts[starts[i] : starts[i + 1]].sum()) + held[i]
            cost = problem.cost.effort * effort + problem.cost.time * (t1 + dwell - t0)
            segments.append({"goal": f"goals[{i}]", "xy": list(problem.goals[i].endpoint.xy), "start_s": t0, "arrive_s": t1,
                             "end_s": t1 + float(dwell), "dwell_s": float(dwell), "effort": effort, "cost": cost})
        total = sum(s["cost"] for s in segments)
        for segment in segments:
            segment["cost_share"] = segment["cost"] / total if total > 0 else float("nan")
        plan.phases["segments"] = segments


def replay(plan) -> None:
    """The audit's open-loop replay, phase by phase: each moving phase's torques from
    the plan's state at its start, its error at its end against the plan's state
    there (the point, at rest at a goal). Open loop over a whole cycle, through the
    unstable rests, would only measure how fast errors grow."""
    from .integrate import integrate_torques

    if plan.audit is None:
        return
    from . import compiled

    compile = compiled.serves(plan.problem.transcription.jit)  # as the audit's own replay
    _, spans = junction_breaks(plan)
    angle = velocity = 0.0
    for first, last in spans:
        a, b = float(plan.t[first]), float(plan.t[last])
        # steps well inside the shortest interval: refinement packs a hold's steep torque into a few short ones
        shortest = float(np.diff(plan.t[first : last + 1]).min())
        times = np.linspace(a, b, int(min(MAX_REPLAY_STEPS, max(400, 8 * (last - first), np.ceil(4 * (b - a) / shortest)))) + 1)
        end = integrate_torques(plan.problem.arm, plan.trajectory.state([a])[0], times, plan.trajectory.torque, substeps=1, compile=compile)[-1]
        target = plan.trajectory.state([b])[0]
        angle = max(angle, float(np.abs(end[:2] - target[:2]).max()))
        velocity = max(velocity, float(np.abs(end[2:] - target[2:]).max()))
    plan.audit.replay_error, plan.audit.replay_velocity_error = angle, velocity


def summary(plan) -> dict:
    """The fields ``summary.json`` adds for a plan with phases: ``via`` (each
    point's time passed [s] and miss [m]) or ``goals`` and ``segments``."""
    return dict(plan.phases) if getattr(plan, "phases", None) else {}
