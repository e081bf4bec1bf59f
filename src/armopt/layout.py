"""The NLP's layout: its parameter vector ``p`` and its decision vector ``x``.

``p`` holds the data of one problem (:class:`Parameters`). ``x`` is stage-major:
for each of the N intervals its stage state ``s_k`` and its controls ``w_k``
(:class:`StageLayout`), then the final stage state. The functions below are the
one place that knows where a problem's data, bounds and guess go in these
vectors and how a solution reads back as a trajectory; :class:`armopt.nlp.Built`
offers them as methods, so a caller never indexes the vectors itself.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from . import dynamics, geometry, phases, transcription
from .buffers import Buffered
from .problem import Problem
from .searchspace import Guess, goal_state, guess_motion
from .trajectory import PiecewisePolynomial, Trajectory
from .transcription import NU, NX

if TYPE_CHECKING:
    from . import nlp

#: NLP parameters per obstacle: a circle's centre and radius; a box's four
#: corners; a wall's unit normal and offset ``n . p``.
OBSTACLE_PARAMETERS = {"circle": 3, "box": 8, "wall": 3}


def bodies(structure: "Structure") -> int:
    """How many bodies keep out of the obstacles: the two links, or the tip alone."""
    return 1 if structure.collision == "end-effector" else 2


def separation_layout(structure: "Structure") -> list[tuple[int, int, int]]:
    """The separation variables of one collocation point, in order: one
    ``(body, obstacle, size)`` per body and obstacle that needs them. A circle
    against a link capsule takes the separating line's normal ``n`` (|n| <= 1);
    a box takes ``n`` and the line's offset ``beta``; a wall, or a circle
    against the tip point, needs none (docs/collision.md)."""
    layout = []
    for body in range(bodies(structure)):
        for j, shape in enumerate(structure.obstacles):
            size = {"circle": 0 if structure.collision == "end-effector" else 2, "box": 3, "wall": 0}[shape]
            if size:
                layout.append((body, j, size))
    return layout

class Parameters:
    """Layout of the NLP parameter vector ``p``.

    The last ``intervals`` entries are the mesh: each interval's length as a
    fraction of the duration (they sum to 1), so ``h_k = duration * mesh[k]``.
    A stage sees the shared entries (everything before ``mesh``) followed by
    its own fraction (:attr:`stage_size` entries in all), which is how a
    non-uniform mesh, and moving its points, needs no rebuild.
    """

    def __init__(self, obstacles, intervals: int = 1, bodies: int = 2, junctions: int | None = None):
        if isinstance(obstacles, int):
            obstacles = ("circle",) * obstacles
        self.intervals = intervals
        self.slices = {}
        #: where each obstacle's own parameters start inside the ``obstacles`` slice
        self.obstacle_offsets = list(np.cumsum([0] + [OBSTACLE_PARAMETERS[o] for o in obstacles])[:-1])
        offset = 0
        for name, size in (
            ("arm", len(dynamics.PARAMETER_NAMES)),
            ("start", NX),
            ("goal", NX),
            ("duration", 1),
            ("effort_weight", 1),
            ("time_weight", 1),
            ("elbow", 2),
            ("torque_limit", NU),
            ("velocity_limit", 2),
            ("obstacles", sum(OBSTACLE_PARAMETERS[o] for o in obstacles)),
            # inflation [m] of each (body, obstacle) clearance, body-major
            ("margins", bodies * len(obstacles)),
            ("link_radius", 2),
            ("angles", 4),  # q1min, q1max, q2min, q2max [rad]
            ("torque_rate", NU),  # [N m/s]
            # phases (armopt.phases): each junction's point, velocity and time; the
            # moving time's bounds; the dwells. Empty for a plain reach.
            ("junctions", 5 * (junctions or 0)),
            ("phase_total", 0 if junctions is None else 2),
            ("dwells", 0 if junctions is None else junctions + 1),
            ("mesh", intervals),
        ):
            self.slices[name] = slice(offset, offset + size)
            offset += size
        self.size = offset
        #: a stage's parameters: the shared ones, then its own mesh fraction
        self.shared = self.slices["mesh"].start
        self.stage_size = self.shared + 1

    def pack(self, **values) -> np.ndarray:
        """``p`` from named values; ``mesh`` defaults to the uniform one."""
        p = np.zeros(self.size)
        p[self.slices["mesh"]] = 1.0 / self.intervals
        for name, value in values.items():
            if value is None:
                continue
            p[self.slices[name]] = np.ravel(value)
        return p

    def mesh(self, p) -> np.ndarray:
        """The interval fractions in ``p`` (shape (N,), summing to 1)."""
        return np.asarray(p, dtype=float).ravel()[self.slices["mesh"]]

    def per_stage(self, P):
        """The stages' parameters from the NLP's ``P``: shape (stage_size, N),
        column ``k`` the shared entries and interval ``k``'s fraction."""
        return ca.vertcat(ca.repmat(P[: self.shared], 1, self.intervals), ca.reshape(P[self.slices["mesh"]], 1, self.intervals))


def _offsets(components, start=0):
    offsets, offset = {}, start
    for c in components:
        offsets[c.name] = (offset, c.size, c)
        offset += c.size
    return offsets, offset


@dataclass
class StageLayout:
    """Where each block of one stage sits: ``s_k`` (``n_state`` entries) on top
    of ``w_k`` (to ``n_stage``), as ``name -> (offset, size, component)``."""

    components: dict
    state_offsets: dict
    control_offsets: dict
    n_state: int
    n_stage: int
    #: blocks that are the next stage's state (compact layout): alias -> target
    aliases: dict
    #: the scheme's next-node blocks that exist in this layout
    next_names: list
    #: the blocks that copy the next stage state are the next stage's (IPOPT), or
    #: variables of their own tied by gap rows (fatrop's stage-wise layout)
    compact: bool
    #: the next node is the scheme's rule solved explicitly, not a variable
    next_given: bool
    explicit: bool
    free: bool
    #: the midpoint state is the scheme's :meth:`~armopt.transcription.Scheme.midpoint_rule`, not a variable
    midpoint_given: bool = False


def stage_layout(structure, scheme: transcription.Scheme) -> StageLayout:
    """The blocks of one stage for ``structure`` (an :class:`armopt.nlp.Structure`)."""
    free = structure.free_duration
    state_parts, control_parts = scheme.stage_state(), scheme.stage_controls()
    explicit = structure.dynamics == "explicit"
    if explicit:  # accelerations are expressions, not variables
        state_parts = [c for c in state_parts if c.kind != "accel"]
        control_parts = [c for c in control_parts if c.kind != "accel"]
    if free:
        state_parts = state_parts + [transcription.Component("T", "duration", 1)]
    components = {c.name: c for c in state_parts + control_parts}
    # Compact layout (for IPOPT): the blocks that only copy the next stage state
    # are not variables of their own but the next stage's; no gap rows.
    # Stage-wise layout (for fatrop): they are variables, tied by gap rows.
    compact = structure.solver != "fatrop"
    present = {c.name for c in state_parts + control_parts}
    next_names = [n for n in scheme.next_state_names() if n in present]
    aliases = dict(zip(next_names, [c.name for c in state_parts])) if compact else {}
    control_parts = [c for c in control_parts if c.name not in aliases]
    # One block of separation variables per collocation point the stage owns (docs/collision.md).
    n_separation = sum(size for _, _, size in separation_layout(structure))
    if n_separation:
        offsets = {c.name: c.offset for c in state_parts + control_parts + scheme.stage_controls()}
        control_parts = control_parts + [
            transcription.Component(f"sep_{xs}", "separation", n_separation, offsets[xs]) for xs, _, _ in scheme.points({}, last=False)
        ]
    # Stage-wise, where the scheme's rule gives the next node explicitly, the next
    # node is that expression rather than a copy: a narrower stage for fatrop.
    next_given = not compact and not explicit and scheme.solves_next_node
    if next_given:
        control_parts = [c for c in control_parts if c.name != "xn"]
    # Compressed Hermite-Simpson: the midpoint state is the scheme's expression.
    midpoint_given = structure.compressed and scheme.midpoint_rule is not None
    if midpoint_given:
        control_parts = [c for c in control_parts if c.name != "xm"]
    state_offsets, n_state = _offsets(state_parts)
    control_offsets, n_stage = _offsets(control_parts, n_state)
    return StageLayout(
        components=components, state_offsets=state_offsets, control_offsets=control_offsets, n_state=n_state,
        n_stage=n_stage, aliases=aliases, next_names=next_names, compact=compact, next_given=next_given,
        explicit=explicit, free=free, midpoint_given=midpoint_given,
    )


def index_maps(stages: StageLayout, N: int) -> tuple[dict, dict]:
    """Where each block of each stage sits in the decision vector: per block
    name, shape (N, size) over the stages, and shape (size,) in the final stage."""
    n_stage = stages.n_stage
    blocks = {**stages.state_offsets, **stages.control_offsets}
    index = {name: np.array([k * n_stage + o + np.arange(n) for k in range(N)]) for name, (o, n, _) in blocks.items()}
    last = {name: N * n_stage + o + np.arange(n) for name, (o, n, _) in stages.state_offsets.items()}
    for alias, target in stages.aliases.items():  # an alias is the next stage's block
        o, n, _ = stages.state_offsets[target]
        index[alias] = np.array([(k + 1) * n_stage + o + np.arange(n) for k in range(N)])
    return index, last


# ---------------------------------------------------------------------- a problem on the vectors
# ``built`` below is an :class:`armopt.nlp.Built`; with phases (via points and
# goals), :mod:`armopt.phases` adds its part of each vector.
def mesh_of(problem: Problem) -> np.ndarray:
    """The problem's mesh: each interval's fraction of the duration, shape (N,),
    summing to 1 (uniform unless :func:`armopt.refine.refine` moved its points)."""
    tr = problem.transcription
    if tr.mesh is not None:
        return np.asarray(tr.mesh, dtype=float)
    return np.full(tr.intervals, 1.0 / tr.intervals)


def mesh_for(built: "nlp.Built", problem: Problem) -> np.ndarray:
    """The problem's mesh where ``built`` has its interval count (else uniform: a
    coarse screening mesh of the search)."""
    N = built.structure.intervals
    mesh = mesh_of(problem)
    return mesh if len(mesh) == N else np.full(N, 1.0 / N)


def node_fractions(mesh: np.ndarray) -> np.ndarray:
    """The nodes' times as fractions of the duration, shape (N + 1,), from 0 to 1."""
    breaks = np.concatenate([[0.0], np.cumsum(mesh)])
    breaks[-1] = 1.0
    return breaks


def guess_vector(built: "nlp.Built", problem: Problem, guess: Guess) -> np.ndarray:
    """The guess on the NLP's blocks; torques by inverse dynamics along it, so the
    guess satisfies the dynamics and only the cost is left to improve."""
    if built.structure.phases:
        return phases.initial_vector(built, problem, guess)
    arm = problem.arm
    S_inv = np.linalg.inv(arm.actuation_matrix)

    def sample(t):
        q, qd, qdd = guess_motion(problem, guess, t)
        return np.hstack([q, qd]), qdd, _inverse_dynamics(arm, q, qd, qdd) @ S_inv.T

    return initial_vector(built, sample, guess.duration, mesh_for(built, problem), problem)


def initial_vector(built: "nlp.Built", sample, duration: float, mesh: np.ndarray | None = None, problem: Problem | None = None) -> np.ndarray:
    """A motion on the NLP's blocks: ``sample(t)`` gives states (n, 4),
    accelerations (n, 2) and motor torques (n, 2) at times ``t`` [s], taken at
    each block's time on ``mesh`` (interval fractions; default uniform); it is
    called once, on every block's times together. With obstacles, ``problem``
    gives the separating lines' guess (:func:`separation_guess`)."""
    N = built.structure.intervals
    T = duration
    x0 = np.zeros(built.nx)
    mesh = np.full(N, 1.0 / N) if mesh is None else np.asarray(mesh, dtype=float)
    starts = node_fractions(mesh)[:-1]
    # The blocks at the same point of every stage (a state and its torque) share
    # their times, and a block that is the next stage's own (an alias) is
    # written there: the motion is sampled once at each distinct time (101 of
    # the 302 block times of a 50-interval Hermite-Simpson NLP).
    blocks = [(c, built.index[name], False) for name, c in built.components.items() if name not in built.aliases]
    blocks += [(built.components[name], idx[None, :], True) for name, idx in built.last.items()]
    timed = []
    for component, idx, last in blocks:
        if component.kind == "duration":
            x0[idx] = T
        else:
            timed.append((component, idx, (component.offset, last)))
    if not timed:
        return x0
    times: dict = {}
    for component, _, key in timed:
        if key not in times:
            times[key] = np.array([T]) if key[1] else np.minimum(starts + component.offset * mesh, 1.0) * T
    state, accel, torque = sample(np.concatenate(list(times.values())))
    ends = np.cumsum([0] + [len(t) for t in times.values()])
    rows = {key: slice(a, b) for key, a, b in zip(times, ends[:-1], ends[1:])}
    for component, idx, key in timed:
        at = rows[key]
        if component.kind == "separation":
            x0[idx] = separation_guess(built.structure, problem, state[at, :2])
        elif component.kind == "state":
            x0[idx] = state[at]
        elif component.kind == "accel":
            x0[idx] = accel[at]
        elif component.kind == "torque":
            x0[idx] = torque[at]
    return x0


def separation_guess(structure: "nlp.Structure", problem: Problem, q: np.ndarray) -> np.ndarray:
    """Separating lines (docs/collision.md) for configurations ``q`` (n, 2): for each
    body and obstacle, the line midway between them, normal to their nearest
    points (where they overlap, along the least penetration). Shape (n, size)."""
    q = np.atleast_2d(q)
    ends = geometry.bodies(problem, q)
    rows = np.zeros((len(q), sum(size for *_, size in separation_layout(structure))))
    for i in range(len(q)):
        values = []
        for body, j, size in separation_layout(structure):
            _, a, b, _ = ends[body]
            normal, beta = geometry.separating_line(a[i], b[i], problem.obstacles[j])
            values += [normal[0], normal[1], beta][:size]
        rows[i] = values
    return rows


def _inverse_dynamics(arm, q, qd, qdd) -> np.ndarray:
    """Generalized forces along a sampled motion: (n, 2) arrays in, (n, 2) out."""
    return _batched_forces(len(q))(q.T, qd.T, qdd.T, arm.parameters)[0].T


@functools.lru_cache(maxsize=64)
def _batched_forces(n: int) -> Buffered:
    """:data:`armopt.dynamics.generalized_forces` on n columns as one SX function:
    a third of the time of the Function's own column-wise call (0.1 against
    0.3 ms at n = 251; the guess of a 50-interval Hermite-Simpson NLP samples
    101 times)."""
    q, qd, qdd = (ca.SX.sym(name, 2, n) for name in ("q", "qd", "qdd"))
    p = ca.SX.sym("p", len(dynamics.PARAMETER_NAMES))
    return Buffered(ca.Function("generalized_forces_n", [q, qd, qdd, p], [dynamics.generalized_forces(q, qd, qdd, p)]))


def obstacle_parameters(obstacle) -> list[float]:
    """One obstacle's NLP parameters (:data:`armopt.nlp.OBSTACLE_PARAMETERS`)."""
    if obstacle.shape == "circle":
        return [*obstacle.center, obstacle.radius]
    if obstacle.shape == "box":
        return list(geometry.box_corners(obstacle).ravel())
    return [*obstacle.normal, float(np.dot(obstacle.normal, obstacle.point))]


def pack(built: "nlp.Built", problem: Problem, winding: int, duration: float, margins=None) -> np.ndarray:
    """The NLP's data. ``margins`` [m], shape (bodies, obstacles), inflate each
    body's required clearance from each obstacle (see :func:`armopt.clearance.clear_densely`)."""
    margins = np.zeros((bodies(built.structure), len(problem.obstacles))) if margins is None else np.asarray(margins, dtype=float)
    obstacles = [v for o in problem.obstacles for v in obstacle_parameters(o)]
    p = built.parameters.pack(
        arm=problem.arm.parameters,
        start=problem.start.state,
        goal=goal_state(problem, winding),
        duration=duration,
        effort_weight=problem.cost.effort,
        time_weight=problem.cost.time,
        elbow=problem.limits.elbow if problem.limits.elbow is not None else (0.0, 0.0),
        torque_limit=problem.limits.torque if problem.limits.torque is not None else (0.0, 0.0),
        velocity_limit=problem.limits.velocity if problem.limits.velocity is not None else (0.0, 0.0),
        obstacles=obstacles,
        margins=margins.ravel(),
        link_radius=problem.arm.link_radius,
        angles=np.ravel(problem.limits.angles) if problem.limits.angles is not None else np.zeros(4),
        torque_rate=problem.limits.torque_rate if problem.limits.torque_rate is not None else (0.0, 0.0),
        mesh=mesh_for(built, problem),
    )
    return phases.parameters(built, problem, p) if built.structure.phases else p


def bounds(built: "nlp.Built", problem: Problem) -> tuple[np.ndarray, np.ndarray]:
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
        elif component.kind == "duration" and problem.duration.free:
            lbx[idx], ubx[idx] = problem.duration.min, problem.duration.max
        if component.kind == "state" and limits.angles is not None:
            ranges = np.array(limits.angles)
            lbx[idx[:, :2]], ubx[idx[:, :2]] = ranges[:, 0], ranges[:, 1]
    for endpoint, at_start in ((problem.start, True), (problem.goal, False)):
        if endpoint.hold:
            idx, value = hold(built, problem, endpoint, at_start)
            lbx[idx], ubx[idx] = value, value
    if built.structure.phases:
        phases.bounds(built, problem, lbx, ubx)
    return lbx, ubx


def hold(built: "nlp.Built", problem: Problem, endpoint, at_start: bool):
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


def trajectory(built: "nlp.Built", x: np.ndarray, p: np.ndarray, duration: float) -> Trajectory:
    """The scheme's own polynomials, evaluated from the same symbolic coefficients the NLP uses."""
    N = built.structure.intervals
    V = x[: built.n_stage * N].reshape(N, built.n_stage).T
    S_next = np.hstack([V[: built.n_state, 1:], x[built.n_stage * N :, None]])
    x_coeffs, u_coeffs = built.coefficients_call(V[: built.n_state], V[built.n_state :], S_next, p)
    x_coeffs = x_coeffs.reshape(4, N, -1).transpose(1, 2, 0)
    u_coeffs = u_coeffs.reshape(2, N, -1).transpose(1, 2, 0)
    if built.structure.phases:
        return phases.trajectory(built, x, p, x_coeffs, u_coeffs)
    breaks = duration * node_fractions(built.parameters.mesh(p))
    return Trajectory(PiecewisePolynomial(breaks, x_coeffs), PiecewisePolynomial(breaks, u_coeffs))


def duration(built: "nlp.Built", problem: Problem, x: np.ndarray) -> float:
    """The plan's duration [s]: the problem's, or the solution's when free."""
    if built.structure.phases:
        return phases.duration(built, problem, x)
    return float(x[built.last["T"]][0]) if problem.duration.free else float(problem.duration.value)
