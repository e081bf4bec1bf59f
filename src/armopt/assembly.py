"""The NLP over the whole mesh, assembled from one stage (:mod:`armopt.stages`).

The stage's SX functions are mapped over the N stages in MX, and the NLP's
constraint vector ``g``, its bounds and its objective are assembled from the
mapped rows, with the final node's and the start's rows and, with phases, the
junctions' (:func:`armopt.phases.nlp_rows`). The derivatives are one stage's SX
derivatives, mapped too and scattered into the NLP's sparse matrices
(:func:`derivatives`), so construction is one stage's symbolic work.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .layout import Parameters, StageLayout
from .stages import Stage
from .transcription import NX


@dataclass
class Assembly:
    """The NLP's vectors and functions: ``x``, ``p``, ``f``, ``g`` with its bounds."""

    x: ca.MX
    P: ca.MX
    objective: ca.MX
    g: ca.MX
    lbg: np.ndarray
    ubg: np.ndarray
    #: per row of g, whether it is an equality (fatrop's ``equality`` option)
    equality: list
    #: effort(x, p): the plain effort integral (the scheme's quadrature)
    effort: ca.Function
    #: stage_efforts(x, p) -> (1, N), with phases; else None
    stage_efforts: ca.Function | None
    #: (S_k, W_k, S_next, p) -> the interpolants' monomial coefficients, all stages
    coefficients: ca.Function
    #: the mapped derivative functions for the solver, and its ``nlp_g`` and
    #: ``nlp_f`` for the function cache (see :func:`derivatives`), or None
    #: where CasADi differentiates (``expand``, or phases)
    derivatives: tuple[dict, dict] | None
    #: whether ``compile`` gave the stage's derivatives compiled
    compiled: bool = False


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


def stage_derivatives(stage, form, function_options) -> list:
    """One stage's derivative functions, in SX, not yet mapped: the rows with
    their Jacobian, the effort with its gradient, and the Lagrangian's Hessian
    (see :func:`derivatives` for ``form``); then the rows and the effort alone."""
    s, w, s_next, p, rows_expr, effort_expr, n_rows = stage
    whole = form == "fatrop"
    z = ca.vertcat(s, w, s_next)
    lam = ca.SX.sym("lam", n_rows)
    sigma = ca.SX.sym("sigma")  # lam_f times the effort weight
    jac_stage = ca.Function("jac_stage", [s, w, s_next, p], [rows_expr, ca.jacobian(rows_expr, z)], function_options)
    grad_stage = ca.Function("grad_stage", [s, w, s_next, p], [effort_expr, ca.gradient(effort_expr, z)], function_options)
    # Global indices grow with local ones, so each block's upper triangle lands
    # in the global upper triangle: for IPOPT only that half is computed.
    stage_hessian, stage_lag_grad = ca.hessian(sigma * effort_expr + ca.dot(lam, rows_expr), z)
    stage_hessian = stage_hessian if whole else ca.triu(stage_hessian)
    hess_stage = ca.Function(
        "hess_stage", [s, w, s_next, p, lam, sigma], [stage_hessian, stage_lag_grad if whole else ca.SX(0, 1)], function_options
    )
    # The rows and the effort themselves too: the solvers evaluate them at every
    # trial point of their line search (compiled, at N = 50, 0.23 -> 0.10 ms a solve).
    rows_stage = ca.Function("rows_stage", [s, w, s_next, p], [rows_expr], function_options)
    effort_stage = ca.Function("effort_stage", [s, w, s_next, p], [effort_expr], function_options)
    return [jac_stage, grad_stage, hess_stage, rows_stage, effort_stage]


def derivatives(x, P, P_stages, assemble_g, assemble_f, stage_functions, final, start_rows, layout_info, form):
    """The NLP's derivative functions, assembled from one stage's SX derivatives
    (``stage_functions``, from :func:`stage_derivatives`, perhaps compiled)
    mapped over the stages, so construction is one stage's symbolic work rather
    than the whole NLP's, and evaluation is one mapped call per derivative.

    ``form`` gives each solver the signatures it asks for: IPOPT takes
    ``grad_f`` as (f, grad), ``jac_g`` as (g, jac) and the upper triangle of the
    Lagrangian's Hessian; fatrop takes ``grad_f`` as grad alone, and the Hessian
    whole (both triangles) beside the Lagrangian's gradient, from which it
    builds each stage's quadratic model. Returns the derivatives by the
    solver's names, and ``nlp_g`` and ``nlp_f`` (the rows and the objective)
    for its function cache.
    """
    N, n_state, n_stage, n_rows, row_of, final_row0, free_T, weights = layout_info
    s_f, p, rows_final = final
    whole = form == "fatrop"
    jac_one, grad_one, hess_one = stage_functions[:3]  # then the rows' and the effort's
    n_z = jac_one.size_out(1)[1]
    jac_stage, grad_stage, hess_stage = jac_one.map(N), grad_one.map(N), hess_one.map(N)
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
    # The rows and the effort themselves, for the solver's line search (the
    # function cache: :func:`armopt.nlp._build`), from the stage's own functions.
    rows_one, effort_one = (f.map(N) for f in stage_functions[3:])
    values_of = {
        "nlp_g": ca.Function("nlp_g", [x, P], [assemble_g(rows_one(S_k, W_k, S_next, P_stages))], ["x", "p"], ["g"]),
        "nlp_f": ca.Function("nlp_f", [x, P], [assemble_f(effort_one(S_k, W_k, S_next, P_stages))], ["x", "p"], ["f"]),
    }
    stage_rows, J_blocks = jac_stage(S_k, W_k, S_next, P_stages)
    g = assemble_g(stage_rows)
    ng, nx = g.numel(), x.numel()

    # Jacobian: stage blocks (no overlap in rows), the final block, the constant start rows.
    rows, cols = _block_entries(jac_one.sparsity_out(1), N, [row_of(k) for k in range(N)], col_offsets)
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
    h_sp = hess_one.sparsity_out(0)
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
        return {"grad_f": grad_f, "jac_g": jac_g, "hess_lag": hess_lag}, values_of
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
    return {"nlp_grad_f": grad_f, "nlp_jac_g": jac_g, "nlp_hess_l": hess_lag}, values_of



def assemble(structure, layout: Parameters, stages: StageLayout, stage: Stage, function_options: dict, compile=None) -> Assembly:
    """The NLP of ``structure`` (an :class:`armopt.nlp.Structure`) from its ``stage``.

    ``compile``: called with the stage's derivative functions (where armopt
    supplies them: the solver evaluates them at every iteration), returns the
    functions to map instead (compiled ones, :mod:`armopt.compiled`), or None
    to keep them. The NLP's own expressions of the rows and the effort stay in
    SX (CasADi's interfaces build their read-outs from them; compiled in their
    place, IPOPT's fails at init); the solvers evaluate them through ``nlp_g``
    and ``nlp_f``, mapped from the stage's functions like the derivatives."""
    N = structure.intervals
    free, compact = stages.free, stages.compact
    state_offsets, n_state, n_stage = stages.state_offsets, stages.n_state, stages.n_stage
    s, w, s_next, p = stage.s, stage.w, stage.s_next, stage.p
    gap, collocation, inequalities, effort_expr = stage.gap, stage.collocation, stage.inequalities, stage.effort
    stage_fn, effort_fn, coefficients_stage, final_fn, start_fn = stage.rows, stage.effort_fn, stage.coefficients, stage.final, stage.start
    P = ca.MX.sym("p", layout.size)
    V = ca.MX.sym("V", n_stage, N)
    s_last = ca.MX.sym("s_last", n_state)
    S_k, W_k = V[:n_state, :], V[n_state:, :]
    S_next = ca.horzcat(V[:n_state, 1:], s_last) if N > 1 else s_last
    P_stages = layout.per_stage(P)
    n_gap, n_coll, n_ineq = gap.numel(), collocation.numel(), inequalities.numel()
    # The derivatives are one stage's, mapped (armopt's own), except with an
    # expanded NLP or phases, whose junction rows are not stage-wise: there CasADi differentiates.
    mapped_derivatives = not structure.expand and not structure.phases
    functions, was_compiled = [], False
    if mapped_derivatives:
        functions = stage_derivatives(
            (s, w, s_next, p, ca.vertcat(gap, collocation, inequalities), effort_expr, n_gap + n_coll + n_ineq), structure.solver, function_options
        )
        if compile is not None:
            loaded = compile(functions)
            functions, was_compiled = (loaded, True) if loaded else (functions, False)
    gaps, colls, ineqs = stage_fn.map(N)(S_k, W_k, S_next, P_stages)
    efforts = effort_fn.map(N)(S_k, W_k, S_next, P_stages)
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
    if mapped_derivatives:
        n_rows = n_gap + n_coll + n_ineq
        n_rest = n_rows - n_gap

        def row_of(k):
            local = np.arange(n_rows)
            if k == 0:
                return np.where(local < n_gap, local, local + NX)
            return n_gap + NX + n_rest + (k - 1) * n_rows + local

        final_rows = ca.vertcat(*final_fn(s, p))
        x_offset = state_offsets["x"][0]
        mapped = derivatives(
            x,
            P,
            P_stages,
            assemble_g,
            assemble_f,
            functions,
            (s, p, final_rows),
            (n_gap + np.arange(NX), x_offset + np.arange(NX)),
            (
                N, n_state, n_stage, n_rows, row_of, n_gap + NX + n_rest + (N - 1) * n_rows,
                N * n_stage + state_offsets["T"][0] if free else None,
                (P[layout.slices["effort_weight"]][0], P[layout.slices["time_weight"]][0]),
            ),
            form=structure.solver,
        )
    else:
        mapped = None
    return Assembly(
        x=x, P=P, objective=objective, g=g, lbg=lower, ubg=upper, equality=equality, effort=effort,
        stage_efforts=stage_efforts, coefficients=coefficients_fn, derivatives=mapped, compiled=was_compiled,
    )
