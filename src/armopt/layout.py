"""The NLP's layout: its parameter vector ``p`` and its decision vector ``x``.

``p`` holds the data of one problem (:class:`Parameters`). ``x`` is stage-major:
for each of the N intervals its stage state ``s_k`` and its controls ``w_k``
(:class:`StageLayout`), then the final stage state. The functions below are the
one place that knows where a problem's data, bounds and guess go in these
vectors and how a solution reads back as a trajectory; :class:`armopt.nlp.Built`
offers them as methods, so a caller never indexes the vectors itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import dynamics, transcription
from .transcription import NU, NX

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
    state_offsets, n_state = _offsets(state_parts)
    control_offsets, n_stage = _offsets(control_parts, n_state)
    return StageLayout(
        components=components, state_offsets=state_offsets, control_offsets=control_offsets, n_state=n_state,
        n_stage=n_stage, aliases=aliases, next_names=next_names, compact=compact, next_given=next_given,
        explicit=explicit, free=free,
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
