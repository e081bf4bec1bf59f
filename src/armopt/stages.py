"""One stage of the collocation NLP, symbolic in SX: one interval's equations,
rows and limits (docs/transcription.md).

A stage sees its state ``s_k``, its controls ``w_k``, the next stage state
``s_{k+1}`` and its parameters ``p`` (the shared ones and its own mesh
fraction, :meth:`armopt.layout.Parameters.per_stage`). Its rows are the gap
rows (stage-wise layout), the collocation and dynamics equalities, and the
path, keep-out and dense-limit inequalities; the final stage has the rows of
the last node and the goal. :mod:`armopt.assembly` maps them over the mesh.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from . import dynamics, transcription
from .layout import OBSTACLE_PARAMETERS, Parameters, StageLayout, separation_layout


@dataclass
class Stage:
    """One stage's symbols, expressions and functions."""

    s: ca.SX
    w: ca.SX
    s_next: ca.SX
    p: ca.SX
    #: gap-closing rows (= 0), then the collocation and dynamics rows (= 0), then the inequalities (>= 0)
    gap: ca.SX
    collocation: ca.SX
    inequalities: ca.SX
    #: the interval's effort quadrature
    effort: ca.SX
    #: (s, w, s_next, p) -> (gap, collocation, inequalities)
    rows: ca.Function
    #: (s, w, s_next, p) -> effort
    effort_fn: ca.Function
    #: mapped over the N stages: (S, W, S_next, P_stages) -> the interpolants' monomial coefficients
    coefficients: ca.Function
    #: (s_last, p) -> (equalities, inequalities, goal residual) of the final node
    final: ca.Function
    #: (s_0, p) -> the start residual
    start: ca.Function


def stage(structure, scheme: transcription.Scheme, layout: Parameters, stages: StageLayout, function_options: dict) -> Stage:
    """The stage of ``structure`` (an :class:`armopt.nlp.Structure`) on the blocks of ``stages``."""
    N = structure.intervals
    free, explicit, compact, next_given = stages.free, stages.explicit, stages.compact, stages.next_given
    state_offsets, control_offsets, aliases = stages.state_offsets, stages.control_offsets, stages.aliases
    next_names, n_state, n_stage = stages.next_names, stages.n_state, stages.n_stage
    S = ca.DM(dynamics.actuation_matrix(structure.actuation))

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
            if explicit and xs in v and us in v and as_ not in v:
                x = v[xs]
                v[as_] = dynamics.forward_dynamics(x[:2], x[2:], ca.mtimes(S, v[us]), arm)

    substitute_accelerations(blocks)
    if stages.midpoint_given:
        blocks["xm"] = scheme.midpoint_rule(blocks, h)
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
    collocation = ca.vertcat(*[ca.vec(r) for r in scheme.collocation(blocks, h, next_given, stages.midpoint_given)], *point_eq)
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

    return Stage(
        s=s, w=w, s_next=s_next, p=p, gap=gap, collocation=collocation, inequalities=inequalities,
        effort=effort_expr, rows=stage_fn, effort_fn=effort_fn, coefficients=coefficients_stage,
        final=final_fn, start=start_fn,
    )
