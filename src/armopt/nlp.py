"""The collocation NLP: built once per structure, solved many times with new data.

A :class:`Structure` is everything that shapes the NLP's graph (method, mesh,
actuation, free or fixed duration, how many obstacles, whether the elbow is
bounded, which solver). Everything else is data passed at solve time: the arm's
parameters, start and goal states, the fixed duration, the cost weights and the
obstacles go in as NLP parameters ``p``; torque and velocity limits and the
duration bounds are variable bounds. So a second problem of the same structure
costs no construction at all (:func:`build` is cached).
"""

from __future__ import annotations

import functools
import os
import shutil
import tempfile
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import dynamics, transcription
from .errors import ArmoptError
from .transcription import NU, NX

INF = np.inf
#: IPOPT's wall-time limit for one solve [s] (``solver_options`` may change it);
#: a solve that reaches it returns with status ``time-limit``.
MAX_WALL_TIME_S = 120.0


@dataclass(frozen=True)
class Structure:
    method: str
    intervals: int
    degree: int | None
    actuation: str
    free_duration: bool
    #: the obstacles' shapes in order (``circle``, ``box``, ``wall``); an int means that many circles
    obstacles: tuple
    elbow_limits: bool
    torque_limits: bool = False
    velocity_limits: bool = False
    #: joint ranges on the absolute angles (``limits.angles``), held densely
    angle_limits: bool = False
    #: a bound on each motor torque's rate (``limits.torque_rate``), held densely
    torque_rate_limits: bool = False
    solver: str = "ipopt"
    #: extra solver options, as sorted (key, value) pairs of the solver's own dict
    options: tuple = ()
    #: expand the whole NLP to SX and let CasADi differentiate it: several times
    #: slower to build, no faster to solve. Otherwise (either solver) the
    #: derivatives are one stage's SX derivatives mapped over the stages and assembled.
    expand: bool = False
    #: ``implicit``: accelerations are variables and ``M qdd + c + G = S tau`` holds
    #: at each point; ``explicit``: ``qdd = M^-1 (S tau - c - G)`` is substituted.
    dynamics: str = "explicit"
    #: compile the per-stage functions (the hot part of every evaluation) to C
    #: with the system's compiler: ~1 s more to build, solves 1.2x to 1.4x faster.
    jit: bool = False
    #: ``arm``: both link capsules keep out of the obstacles, through separating
    #: lines (docs/collision.md); ``end-effector``: the tip point only.
    collision: str = "arm"
    #: each separating line also separates the obstacle from the bodies at the
    #: neighbouring point in time (docs/collision.md, "Between the points")
    swept: bool = True
    #: via points or the goals of a sequence (docs/phases.md): ``phases`` on, one
    #: :class:`armopt.phases.Junction` per phase boundary; off and empty for a plain reach
    phases: bool = False
    junctions: tuple = ()
    #: how the phases' durations add up: ``fixed`` or ``free`` (rows hold the sum), or ``""``
    phase_total: str = ""

    def __post_init__(self):
        if isinstance(self.obstacles, int):
            object.__setattr__(self, "obstacles", ("circle",) * self.obstacles)
        object.__setattr__(self, "obstacles", tuple(self.obstacles))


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


def compiler() -> str:
    """The C compiler that ``jit`` uses: ``$CC``, else ``gcc``."""
    return os.environ.get("CC") or "gcc"


def has_compiler() -> bool:
    """Whether that compiler is on this machine."""
    return shutil.which(compiler().split()[0]) is not None


def _compiled_options(folder: str) -> dict:
    """Options that compile a per-stage SX function with CasADi's shell compiler,
    writing its source and objects into ``folder`` and leaving their removal to us."""
    cc = compiler()
    if not has_compiler():
        raise ArmoptError(f"transcription.jit: no C compiler {cc!r} on this machine (set CC, or turn jit off)")
    return {
        "cse": True,
        "jit": True,
        "compiler": "shell",
        "jit_name": "stage",
        "jit_cleanup": False,
        "jit_options": {"compiler": cc, "flags": ["-O1"], "verbose": False, "directory": folder, "cleanup": False},
    }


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


@dataclass
class Built:
    """A built NLP and the maps between its vectors and the trajectory."""

    structure: Structure
    scheme: transcription.Scheme
    parameters: Parameters
    solver: ca.Function
    #: index arrays into the decision vector, per block name: shape (N, size)
    index: dict
    #: index of the final stage's blocks, per block name: shape (size,)
    last: dict
    #: the blocks' descriptions, per name
    components: dict
    lbg: np.ndarray
    ubg: np.ndarray
    #: the plain effort integral (the scheme's quadrature) of a solution: effort(x, p)
    effort: ca.Function
    #: monomial coefficients of the interpolants, all stages: (S_k, W_k, p) -> (4 x N(dx+1), 2 x N(du+1))
    coefficients: ca.Function
    #: the stage-major matrix layout: n_state rows of s_k on top of w_k, N columns
    n_state: int
    n_stage: int
    build_time_s: float
    nx: int
    #: each interval's effort quadrature of a solution: stage_efforts(x, p) -> (1, N)
    stage_efforts: ca.Function | None = None


def _solver_options(structure: Structure, equality: list[bool]) -> dict:
    if structure.solver == "ipopt":
        return {
            "print_time": False,
            "expand": True,
            "ipopt": {
                "print_level": 0,
                "sb": "yes",
                # IPOPT's default tolerance: the cost agrees with tol = 1e-10 to
                # ~1e-10 relative, far below the discretisation error, one
                # iteration sooner on most problems.
                "tol": 1e-8,
                "acceptable_tol": 1e-6,
                "max_iter": 500,
                # Every solve has a bound in time as well as in iterations.
                "max_wall_time": MAX_WALL_TIME_S,
                "mu_strategy": "adaptive",
                "hessian_approximation": "exact",
            },
        }
    if structure.solver == "fatrop":
        return {
            "print_time": False,
            "expand": True,
            "structure_detection": "auto",
            "equality": equality,
            # fatrop stalls short of 1e-10 on problems with active bounds.
            "fatrop": {"print_level": 0, "tol": 1e-8, "max_iter": 500},
        }
    raise ValueError(f"solver must be ipopt or fatrop, got {structure.solver!r}")


def _offsets(components, start=0):
    offsets, offset = {}, start
    for c in components:
        offsets[c.name] = (offset, c.size, c)
        offset += c.size
    return offsets, offset


def _assemble(shape, rows, cols, values, upper_only=False):
    """A sparse MX of ``shape`` from contributions ``values[i]`` at ``(rows[i], cols[i])``,
    summed where they coincide (a constant sparse matrix does the scatter)."""
    rows, cols = np.asarray(rows, dtype=int), np.asarray(cols, dtype=int)
    keep = rows <= cols if upper_only else np.ones(len(rows), dtype=bool)
    rows, cols, source = rows[keep], cols[keep], np.nonzero(keep)[0]
    # The distinct positions in column-major order, and where each contribution
    # goes (np.unique(axis=0) would do it, at 30 ms: it imports numpy.ma).
    keys = cols.astype(np.int64) * shape[0] + rows
    order = np.argsort(keys, kind="stable")
    ordered = keys[order]
    first = np.concatenate([[True], ordered[1:] != ordered[:-1]]) if len(ordered) else np.zeros(0, dtype=bool)
    distinct = ordered[first]
    into = np.empty(len(keys), dtype=int)
    into[order] = np.cumsum(first) - 1
    scatter = ca.DM(ca.Sparsity.triplet(len(distinct), len(values.nz) if hasattr(values, "nz") else values.numel(), into.tolist(), source.tolist()), 1.0)
    sparsity = ca.Sparsity.triplet(shape[0], shape[1], (distinct % shape[0]).tolist(), (distinct // shape[0]).tolist())
    return ca.MX(sparsity, ca.mtimes(scatter, values))


def _block_entries(sparsity: ca.Sparsity, blocks: int, row_offsets, col_offsets):
    """Global (row, col) of every nonzero of ``blocks`` horizontally stacked copies of
    ``sparsity``, the k-th shifted by ``row_offsets[k]`` (a map local row -> global row)
    and ``col_offsets[k]``."""
    local_rows, local_cols = (np.asarray(v) for v in sparsity.get_triplet())
    rows = np.concatenate([row_offsets[k][local_rows] for k in range(blocks)])
    cols = np.concatenate([col_offsets[k] + local_cols for k in range(blocks)])
    return rows, cols


def _derivatives(x, P, P_stages, assemble_g, assemble_f, stage, final, start_rows, layout_info, form, function_options):
    """The NLP's derivative functions, assembled from one stage's SX derivatives
    mapped over the stages, so construction is one stage's symbolic work rather
    than the whole NLP's, and evaluation is one mapped call per derivative.

    ``form`` gives each solver the signatures it asks for: IPOPT takes
    ``grad_f`` as (f, grad), ``jac_g`` as (g, jac) and the upper triangle of the
    Lagrangian's Hessian; fatrop takes ``grad_f`` as grad alone, and the Hessian
    whole (both triangles) beside the Lagrangian's gradient, from which it
    builds each stage's quadratic model.
    """
    N, n_state, n_stage, n_rows, row_of, final_row0, free_T, weights = layout_info
    s, w, s_next, p, rows_expr, effort_expr = stage
    s_f, rows_final = final
    whole = form == "fatrop"
    z = ca.vertcat(s, w, s_next)
    n_z = z.numel()
    lam = ca.SX.sym("lam", n_rows)
    sigma = ca.SX.sym("sigma")  # lam_f times the effort weight
    # The rows with their Jacobian, the effort with its gradient: one mapped call each.
    jac_stage = ca.Function("jac_stage", [s, w, s_next, p], [rows_expr, ca.jacobian(rows_expr, z)], function_options).map(N)
    grad_stage = ca.Function("grad_stage", [s, w, s_next, p], [effort_expr, ca.gradient(effort_expr, z)], function_options).map(N)
    # Global indices grow with local ones, so each block's upper triangle lands
    # in the global upper triangle: for IPOPT only that half is computed.
    stage_hessian, stage_lag_grad = ca.hessian(sigma * effort_expr + ca.dot(lam, rows_expr), z)
    stage_hessian = stage_hessian if whole else ca.triu(stage_hessian)
    hess_stage = ca.Function(
        "hess_stage", [s, w, s_next, p, lam, sigma], [stage_hessian, stage_lag_grad if whole else ca.SX(0, 1)], function_options
    ).map(N)
    lam_final = ca.SX.sym("lam_final", rows_final.numel())
    jac_final = ca.Function("jac_final", [s_f, p], [ca.jacobian(rows_final, s_f)])
    final_hessian, final_lag_grad = ca.hessian(ca.dot(lam_final, rows_final), s_f)
    final_hessian = final_hessian if whole else ca.triu(final_hessian)
    hess_final = ca.Function("hess_final", [s_f, p, lam_final], [final_hessian, final_lag_grad if whole else ca.SX(0, 1)])

    V = x[: N * n_stage].reshape((n_stage, N))
    s_last = x[N * n_stage :]
    S_k, W_k = V[:n_state, :], V[n_state:, :]
    S_next = ca.horzcat(V[:n_state, 1:], s_last) if N > 1 else s_last
    col_offsets = [k * n_stage for k in range(N)]
    P_last = P_stages[:, N - 1]
    stage_rows, J_blocks = jac_stage(S_k, W_k, S_next, P_stages)
    g = assemble_g(stage_rows)
    ng, nx = g.numel(), x.numel()

    # Jacobian: stage blocks (no overlap in rows), the final block, the constant start rows.
    rows, cols = _block_entries(ca.jacobian(rows_expr, z).sparsity(), N, [row_of(k) for k in range(N)], col_offsets)
    J_final = jac_final(s_last, P_last)
    f_rows, f_cols = (np.asarray(v) for v in jac_final.sparsity_out(0).get_triplet())
    start_r, start_c = start_rows
    all_rows = np.concatenate([rows, final_row0 + f_rows, start_r])
    all_cols = np.concatenate([cols, N * n_stage + f_cols, start_c])
    values = ca.vertcat(J_blocks.nz[:], J_final.nz[:], ca.DM.ones(len(start_r)))
    jac_g = ca.Function("nlp_jac_g", [x, P], [g, _assemble((ng, nx), all_rows, all_cols, values)], ["x", "p"], ["g", "jac_g_x"])

    # Gradient of the objective: stage blocks overlap where s_next is the next s.
    w_effort, w_time = weights
    stage_efforts, G_blocks = grad_stage(S_k, W_k, S_next, P_stages)
    objective = assemble_f(stage_efforts)
    G_blocks = G_blocks * w_effort
    g_rows = np.concatenate([col_offsets[k] + np.arange(n_z) for k in range(N)])
    g_vals = ca.vec(G_blocks)
    g_cols = np.zeros(len(g_rows), dtype=int)
    if free_T is not None:
        g_rows = np.append(g_rows, free_T)
        g_cols = np.append(g_cols, 0)
        g_vals = ca.vertcat(g_vals, w_time)
    grad = ca.densify(_assemble((nx, 1), g_rows, g_cols, g_vals))
    if whole:
        grad_f = ca.Function("nlp_grad_f", [x, P], [grad], ["x", "p"], ["grad_f_x"])
    else:
        grad_f = ca.Function("nlp_grad_f", [x, P], [objective, grad], ["x", "p"], ["f", "grad_f_x"])

    # Hessian of the Lagrangian: stage blocks summed where they overlap.
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", ng)
    stage_rows = np.array([row_of(k) for k in range(N)]).T  # n_rows x N global row indices
    LAM = ca.reshape(lam_g[stage_rows.T.ravel().tolist()], n_rows, N)
    H_blocks, L_blocks = hess_stage(S_k, W_k, S_next, P_stages, LAM, lam_f * w_effort)
    h_sp = stage_hessian.sparsity()
    h_rows, h_cols = _block_entries(h_sp, N, [np.arange(n_z) + c for c in col_offsets], col_offsets)
    lam_last = lam_g[final_row0 : final_row0 + rows_final.numel()]
    H_final, L_final = hess_final(s_last, P_last, lam_last)
    hf_rows, hf_cols = (np.asarray(v) for v in hess_final.sparsity_out(0).get_triplet())
    hess = _assemble(
        (nx, nx),
        np.concatenate([h_rows, N * n_stage + hf_rows]),
        np.concatenate([h_cols, N * n_stage + hf_cols]),
        ca.vertcat(H_blocks.nz[:], H_final.nz[:]),
        upper_only=not whole,
    )
    if not whole:
        hess_lag = ca.Function("nlp_hess_l", [x, P, lam_f, lam_g], [hess], ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
        return {"grad_f": grad_f, "jac_g": jac_g, "hess_lag": hess_lag}
    # The Lagrangian's gradient: the stages', the final block's, the start rows'
    # (identity columns) and the time term's.
    l_rows = np.concatenate([g_rows[: N * n_z], N * n_stage + np.arange(s_f.numel()), start_c])
    l_vals = ca.vertcat(ca.vec(L_blocks), L_final, lam_g[start_r.tolist()])
    if free_T is not None:
        l_rows = np.append(l_rows, free_T)
        l_vals = ca.vertcat(l_vals, lam_f * w_time)
    lag_grad = ca.densify(_assemble((nx, 1), l_rows, np.zeros(len(l_rows), dtype=int), l_vals))
    hess_lag = ca.Function(
        "nlp_hess_l", [x, P, lam_f, lam_g], [lag_grad, hess], ["x", "p", "lam_f", "lam_g"], ["grad_gamma_x", "hess_gamma_x_x"]
    )
    return {"nlp_grad_f": grad_f, "nlp_jac_g": jac_g, "nlp_hess_l": hess_lag}


@functools.lru_cache(maxsize=64)
def build(structure: Structure) -> Built:
    """Build (once per structure) the NLP and its solver.

    One stage's equations are an SX function; the NLP maps it over the stages
    in MX, so construction and derivatives cost one stage's worth of symbolic
    work, and the stage-major vectors keep fatrop's stage structure.
    """
    if not structure.jit:
        return _build(structure, {"cse": True})
    # Each compiled function is loaded as it is made, so its C source and
    # objects are needed only during the build. They go into a folder of their
    # own, removed when the build ends: never into the user's folder, and not
    # left behind by batch workers, which exit without CasADi's clean-up.
    with tempfile.TemporaryDirectory(prefix="armopt-jit-") as folder:
        return _build(structure, _compiled_options(folder))


def _build(structure: Structure, function_options: dict) -> Built:
    started = time.perf_counter()
    # A torque-rate limit needs a torque continuous at the nodes (Radau's are not, by default).
    scheme = transcription.get(structure.method, structure.degree, continuous_torque=structure.torque_rate_limits)
    N = structure.intervals
    free = structure.free_duration
    layout = Parameters(structure.obstacles, N, bodies(structure), len(structure.junctions) if structure.phases else None)
    S = ca.DM(dynamics.actuation_matrix(structure.actuation))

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

    # ---- one stage, symbolic in SX: p is the shared parameters and this interval's fraction
    p = ca.SX.sym("p", layout.stage_size)
    arm = p[layout.slices["arm"]]
    s = ca.SX.sym("s", n_state)
    w = ca.SX.sym("w", n_stage - n_state)
    s_next = ca.SX.sym("s_next", n_state)
    stage_vars = ca.vertcat(s, w)
    blocks = {name: stage_vars[o : o + n] for name, (o, n, _) in {**state_offsets, **control_offsets}.items()}
    for alias, target in aliases.items():
        o, n, _ = state_offsets[target]
        blocks[alias] = s_next[o : o + n]
    duration = blocks["T"][0] if free else p[layout.slices["duration"]][0]
    h = duration * p[layout.shared]  # the interval's step [s]: a fraction of the duration
    if next_given:
        blocks["xn"] = scheme.next_node(blocks, h)

    def substitute_accelerations(v):
        for xs, us, as_ in scheme.triples():
            if explicit and xs in v and us in v:
                x = v[xs]
                v[as_] = dynamics.forward_dynamics(x[:2], x[2:], ca.mtimes(S, v[us]), arm)

    substitute_accelerations(blocks)

    def dynamics_residual(x, u, a):
        """``M(q) qdd + c + G - S tau``, docs/model.md eq. (EL), in implicit form."""
        return dynamics.inverse_dynamics(x[:2], x[2:], a, arm) - ca.mtimes(S, u)

    def body_ends(x):
        """Each body's segment ends at state ``x`` (the base, a constant, left out)
        and its radius: both link capsules, or the tip alone."""
        tip = dynamics.fk(x[:2], arm)
        if structure.collision == "end-effector":
            return [([tip], 0.0)]
        radius = p[layout.slices["link_radius"]]
        elbow = arm[0] * ca.vertcat(ca.cos(x[0]), ca.sin(x[0]))
        return [([elbow], radius[0]), ([elbow, tip], radius[1])]

    def obstacle_rows(x, separation, partner):
        """Keep-out rows of one point (all >= 0), docs/collision.md. ``separation``
        holds the point's separating lines, or None where it has none (the final
        node, fixed at the goal, which the loader checks): then only the rows that
        need no separation variables. Each line also separates the obstacle from
        the bodies at ``partner``, the neighbouring point in time, so that a link
        cannot jump across a thin obstacle between two points."""
        obstacles = p[layout.slices["obstacles"]]
        margins = p[layout.slices["margins"]]
        n_obstacles = len(structure.obstacles)
        lines = {}
        if separation is not None:
            offset = 0
            for body, j, size in separation_layout(structure):
                lines[body, j] = separation[offset : offset + size]
                offset += size
        partners = body_ends(partner) if (partner is not None and structure.swept) else None
        rows = []
        for body, (ends, r) in enumerate(body_ends(x)):
            # link 1's base end is the origin, on the line's side when beta <= -gap
            base = [ca.SX.zeros(2)] if (structure.collision == "arm" and body == 0) else []
            for j, shape in enumerate(structure.obstacles):
                o = obstacles[layout.obstacle_offsets[j] : layout.obstacle_offsets[j] + OBSTACLE_PARAMETERS[shape]]
                gap = r + margins[body * n_obstacles + j]
                if shape == "wall":  # n . e >= n . p + gap: no variables, and nothing to jump across
                    rows += [ca.dot(o[:2], e) - o[2] - gap for e in ends]
                elif shape == "circle" and structure.collision == "end-effector":
                    rows.append(ca.sumsqr(ends[0] - o[:2]) - (o[2] + gap) ** 2)  # as before issue 12
                elif (body, j) in lines:
                    line = lines[body, j]
                    normal = line[:2]
                    rows.append(1 - ca.sumsqr(normal))
                    points = base + ends + (partners[body][0] if partners is not None else [])
                    if shape == "circle":  # n . (e - c) >= R + gap at every end
                        rows += [ca.dot(normal, e - o[:2]) - o[2] - gap for e in points]
                    else:  # n . e >= beta + gap, n . corner <= beta
                        beta = line[2]
                        rows += [ca.dot(normal, e) - beta - gap for e in points]
                        rows += [beta - ca.dot(normal, o[2 * v : 2 * v + 2]) for v in range(4)]
                        # The box holds the disk of its inradius: this row keeps n away
                        # from 0 when the required gap is 0 (docs/collision.md).
                        centre = (o[0:2] + o[4:6]) / 2
                        inradius = ca.fmin(ca.norm_2(o[2:4] - o[0:2]), ca.norm_2(o[6:8] - o[0:2])) / 2
                        rows.append(beta - ca.dot(normal, centre) - inradius)
        return rows

    def path_rows(x, separation, partner):
        rows = []
        if structure.elbow_limits:
            elbow = p[layout.slices["elbow"]]
            rows += [x[1] - x[0] - elbow[0], elbow[1] - (x[1] - x[0])]
        if structure.obstacles:
            rows += obstacle_rows(x, separation, partner)
        return rows

    # Each point's neighbour in time within the stage's closed interval: the next
    # point where the stage owns the node (trapezoidal, Hermite-Simpson), else the
    # previous one (Radau, whose points end at the next node). Together the pairs
    # cover every two consecutive points of the mesh once.
    point_names = [xs for xs, _, _ in scheme.points({}, last=False)]
    if "x" in point_names:
        sequence = point_names + [scheme.next_state_names()[0]]
        partner_of = dict(zip(sequence[:-1], sequence[1:]))
    else:
        sequence = ["x"] + point_names
        partner_of = dict(zip(sequence[1:], sequence[:-1]))

    def point_rows(v, last):
        equalities, inequalities = [], []
        for xs, us, as_ in scheme.points(v, last):
            if not explicit:
                equalities.append(dynamics_residual(v[xs], v[us], v[as_]))
            inequalities += path_rows(v[xs], None if last else v.get(f"sep_{xs}"), None if last else v[partner_of[xs]])
        return equalities, inequalities

    # Gap-closing rows first (fatrop walks the diagonal of s_{k+1}), then the
    # stage's own rows, which read only s_k and w_k.
    nxt = [blocks[n] for n in next_names] + ([blocks["T"]] if free else [])
    gap = ca.SX(0, 1) if compact else s_next - ca.vertcat(*nxt)
    if compact and free:
        gap = s_next[state_offsets["T"][0]] - blocks["T"]  # T_{k+1} = T_k still
    point_eq, point_ineq = point_rows(blocks, last=False)
    # Dense limits: a polynomial lies within the hull of its Bernstein
    # coefficients, so bounding those (linear in the variables) keeps the
    # torque and velocity within their limits everywhere between the nodes.
    x_coefficients = scheme.state_coefficients(blocks, h)
    u_coefficients = scheme.torque_coefficients(blocks)
    if structure.torque_limits:
        limit = p[layout.slices["torque_limit"]]
        first = 1 if scheme.torque_at_node else 0
        for b in transcription.bernstein(u_coefficients)[first:-1]:
            point_ineq += [limit - b, limit + b]
    if structure.velocity_limits:
        limit = p[layout.slices["velocity_limit"]]
        for b in transcription.bernstein([c[2:] for c in x_coefficients])[1:-1]:
            point_ineq += [limit - b, limit + b]
    if structure.angle_limits:  # the same hull argument for the angles; the nodes are variable bounds
        ranges = p[layout.slices["angles"]]
        low, high = ranges[[0, 2]], ranges[[1, 3]]
        for b in transcription.bernstein([c[:2] for c in x_coefficients])[1:-1]:
            point_ineq += [b - low, high - b]
    if structure.torque_rate_limits:
        # d tau / dt = (1/h) d tau / ds, a polynomial of one degree less: bound all
        # its Bernstein coefficients (its end values included: they are no
        # variables), multiplied through by h > 0 so the rows stay linear.
        limit = p[layout.slices["torque_rate"]]
        slope = [i * c for i, c in enumerate(u_coefficients)][1:]
        for b in transcription.bernstein(slope):
            point_ineq += [limit * h - b, limit * h + b]
    collocation = ca.vertcat(*[ca.vec(r) for r in scheme.collocation(blocks, h, next_given)], *point_eq)
    inequalities = ca.vertcat(*point_ineq) if point_ineq else ca.SX(0, 1)
    stage_fn = ca.Function(
        "stage",
        [s, w, s_next, p],
        [gap, collocation, inequalities],
        ["s", "w", "s_next", "p"],
        ["gap", "collocation", "inequalities"],
        function_options,
    )
    effort_expr = scheme.effort(blocks, h)
    effort_fn = ca.Function("effort_stage", [s, w, s_next, p], [effort_expr], function_options)
    coefficients_stage = ca.Function(
        "coefficients", [s, w, s_next, p], [ca.horzcat(*x_coefficients), ca.horzcat(*u_coefficients)]
    ).map(N)
    final_blocks = {name: s[o : o + n] for name, (o, n, _) in state_offsets.items()}
    substitute_accelerations(final_blocks)
    final_eq, final_ineq = point_rows(final_blocks, last=True)
    final_fn = ca.Function(
        "final",
        [s, p],
        [
            ca.vertcat(*final_eq) if final_eq else ca.SX(0, 1),
            ca.vertcat(*final_ineq) if final_ineq else ca.SX(0, 1),
            final_blocks["x"] - p[layout.slices["goal"]],
        ],
    )
    start_fn = ca.Function("start", [s, p], [final_blocks["x"] - p[layout.slices["start"]]])

    # ---- the NLP, in MX over all stages
    P = ca.MX.sym("p", layout.size)
    V = ca.MX.sym("V", n_stage, N)
    s_last = ca.MX.sym("s_last", n_state)
    S_k, W_k = V[:n_state, :], V[n_state:, :]
    S_next = ca.horzcat(V[:n_state, 1:], s_last) if N > 1 else s_last
    P_stages = layout.per_stage(P)
    gaps, colls, ineqs = stage_fn.map(N)(S_k, W_k, S_next, P_stages)
    efforts = effort_fn.map(N)(S_k, W_k, S_next, P_stages)
    n_gap, n_coll, n_ineq = gap.numel(), collocation.numel(), inequalities.numel()
    final_eq, final_ineq, goal = final_fn(s_last, P_stages[:, N - 1])

    def assemble_g(rows):
        """The constraint vector from the stages' rows (one column per stage)."""
        return ca.vertcat(
            rows[:n_gap, 0],
            start_fn(V[:n_state, 0], P_stages[:, 0]),
            rows[n_gap:, 0],
            ca.vec(rows[:, 1:]),
            final_eq,
            final_ineq,
            goal,
        )

    S_in, W_in, N_in = ca.MX.sym("S", n_state, N), ca.MX.sym("W", n_stage - n_state, N), ca.MX.sym("S_next", n_state, N)
    coefficients_fn = ca.Function(
        "coefficients", [S_in, W_in, N_in, P], coefficients_stage(S_in, W_in, N_in, layout.per_stage(P))
    )
    g = assemble_g(ca.vertcat(gaps, colls, ineqs))
    pattern = [0.0] * n_gap + [0.0] * n_coll + [np.inf] * n_ineq
    upper = np.array(
        pattern[:n_gap] + [0.0] * NX + pattern[n_gap:] + pattern * (N - 1)
        + [0.0] * final_eq.numel()
        + [np.inf] * final_ineq.numel()
        + [0.0] * NX
    )
    lower = np.zeros_like(upper)
    equality = [bool(u == 0.0) for u in upper]

    def assemble_f(stage_efforts):
        objective = P[layout.slices["effort_weight"]][0] * ca.sum2(stage_efforts)
        if free:
            objective += P[layout.slices["time_weight"]][0] * s_last[state_offsets["T"][0]]
        return objective

    objective = assemble_f(efforts)
    if structure.phases:
        # Phases (docs/phases.md): node rows at the junctions, each phase's own
        # duration (its T no longer tied to the next phase's), the time price on their sum.
        from . import phases

        rows, row_lower, row_upper, total = phases.nlp_rows(
            structure, layout, V, s_last, P, state_offsets["x"][0], state_offsets["T"][0] if free else None
        )
        if free:
            for junction in structure.junctions:
                k = junction.node - 1  # the stage whose T-gap row ties it to the next phase
                row = (0 if k == 0 else n_gap + NX + (n_coll + n_ineq) + (k - 1) * (n_gap + n_coll + n_ineq)) + (
                    0 if compact else state_offsets["T"][0]
                )
                lower[row], upper[row] = -np.inf, np.inf
            objective = P[layout.slices["effort_weight"]][0] * ca.sum2(efforts) + P[layout.slices["time_weight"]][0] * total
        g = ca.vertcat(g, rows)
        lower, upper = np.concatenate([lower, row_lower]), np.concatenate([upper, row_upper])
        equality = [bool(lo == hi) for lo, hi in zip(lower, upper)]
    x = ca.vertcat(ca.vec(V), s_last)
    effort = ca.Function("effort", [x, P], [ca.sum2(efforts)]).expand()
    stage_efforts = ca.Function("stage_efforts", [x, P], [efforts]).expand() if structure.phases else None
    nlp = {"x": x, "p": P, "f": objective, "g": g}
    options = _solver_options(structure, equality)
    for key, value in structure.options:
        options[structure.solver][key] = value
    if not structure.expand and not structure.phases:  # the junction rows are not stage-wise: CasADi differentiates
        n_rows = n_gap + n_coll + n_ineq
        n_rest = n_rows - n_gap

        def row_of(k):
            local = np.arange(n_rows)
            if k == 0:
                return np.where(local < n_gap, local, local + NX)
            return n_gap + NX + n_rest + (k - 1) * n_rows + local

        final_rows = ca.vertcat(*final_fn(s, p))
        x_offset = state_offsets["x"][0]
        derivatives = _derivatives(
            x,
            P,
            P_stages,
            assemble_g,
            assemble_f,
            (s, w, s_next, p, ca.vertcat(gap, collocation, inequalities), effort_expr),
            (s, final_rows),
            (n_gap + np.arange(NX), x_offset + np.arange(NX)),
            (
                N, n_state, n_stage, n_rows, row_of, n_gap + NX + n_rest + (N - 1) * n_rows,
                N * n_stage + state_offsets["T"][0] if free else None,
                (P[layout.slices["effort_weight"]][0], P[layout.slices["time_weight"]][0]),
            ),
            form=structure.solver,
            function_options=function_options,
        )
        if structure.solver == "fatrop":
            # fatrop's interface takes no derivative options, but looks its
            # functions up in the function cache before it differentiates.
            options["cache"] = derivatives
        else:
            options.update(derivatives)
        options["expand"] = False  # the derivatives above are mapped SX functions already

    solver = ca.nlpsol("armopt", structure.solver, nlp, options)

    # ---- index maps: where each block of each stage sits in the decision vector
    index = {name: np.array([k * n_stage + o + np.arange(n) for k in range(N)]) for name, (o, n, _) in {**state_offsets, **control_offsets}.items()}
    last = {name: N * n_stage + o + np.arange(n) for name, (o, n, _) in state_offsets.items()}
    for alias, target in aliases.items():  # an alias is the next stage's block
        o, n, _ = state_offsets[target]
        index[alias] = np.array([(k + 1) * n_stage + o + np.arange(n) for k in range(N)])
    return Built(
        structure=structure,
        scheme=scheme,
        parameters=layout,
        solver=solver,
        index=index,
        last=last,
        components={name: c for name, c in components.items() if name in index or name in last},
        lbg=lower,
        ubg=upper,
        effort=effort,
        coefficients=coefficients_fn,
        build_time_s=time.perf_counter() - started,
        nx=int(x.numel()),
        n_state=n_state,
        n_stage=n_stage,
        stage_efforts=stage_efforts,
    )
