"""The planner as optimal control: convergence order, optimality, symmetry, limits."""

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import armopt
from armopt import dynamics, nlp
from armopt.integrate import integrate_torques
from armopt.planner import solve

from conftest import PROBLEMS, make_problem

SCHEMES = [("trapezoidal", None, 2), ("hermite-simpson", None, 4), ("radau", 3, 5)]


@pytest.fixture(scope="module")
def converged_cost():
    """The basic reach's cost from a fine Radau mesh (error ~1e-10 relative)."""
    plan = solve(make_problem(transcription={"method": "radau", "intervals": 120, "degree": 4}))
    assert plan.success
    return plan.cost


def _cost(method, degree, intervals):
    # A fixed uniform mesh: these tests study the schemes, not the refinement.
    tr = {"method": method, "intervals": intervals, "refine": False}
    if degree:
        tr["degree"] = degree
    plan = solve(make_problem(transcription=tr))
    assert plan.converged, plan.message
    return plan


@pytest.mark.parametrize("method, degree, order", SCHEMES)
def test_cost_converges_at_the_schemes_order(method, degree, order, converged_cost):
    meshes = [10, 20, 40]
    errors = [abs(_cost(method, degree, n).cost - converged_cost) for n in meshes]
    observed = [math.log2(errors[i] / errors[i + 1]) for i in range(len(errors) - 1)]
    assert all(abs(o - order) < 0.6 for o in observed), (errors, observed)


@pytest.mark.parametrize("method", ["trapezoidal", "hermite-simpson", "radau"])
def test_explicit_dynamics_reach_the_same_optimum(method):
    implicit = solve(make_problem(transcription={"method": method, "intervals": 20}))
    explicit = solve(make_problem(transcription={"method": method, "intervals": 20, "dynamics": "explicit"}))
    assert explicit.success and explicit.cost == pytest.approx(implicit.cost, rel=1e-8)
    np.testing.assert_allclose(explicit.tau, implicit.tau, atol=1e-4)
    assert explicit.audit.max_defect == pytest.approx(implicit.audit.max_defect, rel=1e-3, abs=1e-6)


def test_accuracy_targets(converged_cost):
    hs = _cost("hermite-simpson", None, 50)
    assert abs(hs.cost - converged_cost) / converged_cost < 1e-5
    assert hs.replay_error < 1e-3
    radau = _cost("radau", 3, 25)
    assert abs(radau.cost - converged_cost) / converged_cost < 1e-6


@pytest.mark.parametrize("form", ["compressed", "separated"])
def test_nodes_and_interpolant_agree_with_the_nlp_variables(basic, form):
    basic = basic.with_changes(transcription=replace(basic.transcription, form=form))
    plan = solve(basic)
    built = nlp.build(armopt.planner.structure_of(basic))
    # The plan's start and goal are the problem's states.
    np.testing.assert_allclose(plan.q[0], basic.start.q, atol=1e-9)
    np.testing.assert_allclose(plan.q[-1], basic.goal.q, atol=1e-9)
    np.testing.assert_allclose(plan.qd[[0, -1]], 0.0, atol=1e-9)
    # Hermite-Simpson's cubic passes through its own midpoint states.
    mid = plan.trajectory.state(plan.t[:-1] + plan.duration / plan.intervals / 2)
    if form == "separated":  # the midpoint states are variables, held to the cubic's
        np.testing.assert_allclose(plan.solution[built.index["xm"]], mid, atol=1e-9)
    else:  # the midpoint states are the cubic's by construction: no variables
        assert "xm" not in built.index and built.nx == 8 * plan.intervals + 6  # x, u, u_m a stage and the last x, u
    # ... which satisfy the dynamics: the defect at the collocation points is ~0.
    u = plan.trajectory.torque(plan.t[:-1] + plan.duration / plan.intervals / 2) @ basic.arm.actuation_matrix.T
    rate = plan.trajectory.state_rate(plan.t[:-1] + plan.duration / plan.intervals / 2)
    f = np.asarray(dynamics.ode.map(plan.intervals)(mid.T, u.T, basic.arm.parameters)).T
    np.testing.assert_allclose(rate, f, atol=1e-6)


@pytest.mark.parametrize(
    "transcription, tolerance",
    [
        ({"method": "hermite-simpson", "intervals": 50}, 1e-6),  # Simpson: O(h^4) on the quartic tau^2
        ({"method": "radau", "intervals": 20, "degree": 3}, 1e-10),  # Radau quadrature: exact for it
    ],
)
def test_the_effort_is_the_integral_of_the_squared_torques(transcription, tolerance):
    plan = solve(make_problem(transcription=transcription))
    # Gauss-Legendre with 5 points on each interval: exact for the torque
    # polynomials squared (degree <= 8), and independent of the schemes' rules.
    nodes, weights = np.polynomial.legendre.leggauss(5)
    breaks = plan.trajectory.state_poly.breaks
    h = np.diff(breaks)
    t = (breaks[:-1, None] + h[:, None] * (nodes[None, :] + 1) / 2).ravel()
    integrand = np.sum(plan.trajectory.torque(t) ** 2, axis=1).reshape(len(h), -1)
    exact = float(np.sum(integrand @ weights * h / 2))
    assert plan.effort == pytest.approx(exact, rel=tolerance)
    assert plan.cost == pytest.approx(plan.effort)


def test_reverse_reach_costs_the_same(basic):
    # Frictionless dynamics are symmetric under time reversal: u(T - t) serves the reverse motion.
    forward = solve(basic)
    backward = solve(make_problem(start={"xy": [-0.4, 1.3]}, goal={"xy": [1.2, -0.6]}))
    assert backward.cost == pytest.approx(forward.cost, rel=1e-8)
    np.testing.assert_allclose(backward.tau[::-1], forward.tau, atol=1e-6)


def test_free_duration_is_no_worse_than_any_fixed_duration():
    weight = 20.0
    # The default global search: a local multi-start can end in a worse basin
    # than a fixed-duration solve (measured with explicit dynamics: 78.24 against 77.99).
    free = solve(
        make_problem(duration={"free": True, "min": 0.5, "max": 3.0, "guess": 1.0}, cost={"effort": 1.0, "time": weight}),
        mode="global",
    )
    assert free.success
    assert 0.5 - 1e-9 <= free.duration <= 3.0 + 1e-9
    for T in (0.6, 1.0, free.duration, 2.0, 2.9):
        fixed = solve(make_problem(duration=T), starts=2)
        assert fixed.success
        assert free.cost <= fixed.effort + weight * T + 1e-6 * free.cost, T
    # Distinct local optima were found and reported; the plan is one of them,
    # refined (the search's costs are on the problem's mesh), and when the best
    # on the mesh moved in its refinement, no rival refined cheaper.
    assert free.search.distinct >= 2
    on_mesh = [o.cost for o in free.search.optima if o.status == "optimal"]
    assert any(abs(free.refinement["meshes"][0]["cost"] - c) <= 1e-9 * c for c in on_mesh)
    if free.search.refined:
        assert free.cost <= min(r["cost"] for r in free.search.refined if r["status"] == "optimal") * (1 + 1e-9)
    else:
        assert free.refinement["meshes"][0]["cost"] == min(on_mesh)


def test_an_active_torque_limit_holds_densely():
    limit = 11.0
    unlimited = solve(make_problem())
    assert np.abs(unlimited.tau).max() > limit + 1  # the limit binds
    plan = solve(make_problem(limits={"torque": [limit, limit]}))
    assert plan.success
    t = plan.trajectory.sample(50)
    peak = np.abs(plan.trajectory.torque(t)).max()
    assert peak <= limit * (1 + 1e-7)
    assert peak >= limit * (1 - 1e-4)  # active
    assert plan.audit.violations["torque"] <= 1e-6
    assert plan.cost > unlimited.cost


@pytest.mark.parametrize("method", ["hermite-simpson", "radau"])
def test_velocity_limits_hold_densely(method):
    plan = solve(make_problem(limits={"velocity": [4.0, 4.0]}, transcription={"method": method, "intervals": 30}))
    assert plan.success
    t = plan.trajectory.sample(50)
    assert np.abs(plan.trajectory.state(t)[:, 2:]).max() <= 4.0 * (1 + 1e-7)


def test_an_obstacle_is_cleared_densely():
    """A tip-only keep-out (the whole arm: tests/test_collision.py)."""
    obstacle = {"center": [0.3, 0.45], "radius": 0.2}
    straight = solve(make_problem(duration=1.2))
    t = straight.trajectory.sample(20)
    tips = np.array([straight.problem.arm.fk(q) for q in straight.trajectory.state(t)[:, :2]])
    assert np.hypot(*(tips - obstacle["center"]).T).min() < obstacle["radius"]  # it was in the way
    plan = solve(make_problem(duration=1.2, obstacles=[obstacle], collision="end-effector"))
    assert plan.success
    tips = np.array([plan.problem.arm.fk(q) for q in plan.trajectory.state(plan.trajectory.sample(50))[:, :2]])
    assert np.hypot(*(tips - obstacle["center"]).T).min() >= obstacle["radius"] * (1 - 1e-6)
    # both sides were tried
    assert any("left" in s.label for s in plan.starts) and any("right" in s.label for s in plan.starts)


def test_an_infeasible_problem_comes_back_as_such():
    plan = solve(make_problem(limits={"torque": [1.0, 1.0]}))
    assert not plan.success
    assert plan.status in ("infeasible", "restoration-failed", "max-iterations", "step-too-small")
    assert np.all(np.isfinite(plan.q))  # the last iterate is kept


def test_repeated_solves_reuse_the_structure(basic):
    first = solve(basic)
    moved = make_problem(goal={"xy": [-0.9, 0.9]}, arm={"masses": [1.3, 0.8]}, duration=1.3)
    second = solve(moved)
    assert second.build_time_s == 0.0
    assert second.success and second.cost != pytest.approx(first.cost)
    # ... and the reused NLP gives what a fresh one would.
    nlp.build.cache_clear()
    fresh = solve(moved)
    assert fresh.build_time_s > 0
    assert fresh.cost == pytest.approx(second.cost, rel=1e-10)


def test_replay_integrator_matches_an_independent_adaptive_one(basic):
    plan = solve(basic)
    arm = basic.arm
    times = np.linspace(0, plan.duration, 801)
    ours = integrate_torques(arm, [*basic.start.q, 0, 0], times, plan.trajectory.torque)

    def rhs(t, x):
        return np.asarray(dynamics.ode(x, arm.actuation_matrix @ plan.trajectory.torque([t])[0], arm.parameters)).ravel()

    reference = solve_ivp(rhs, (0, plan.duration), [*basic.start.q, 0, 0], method="DOP853", rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(ours[-1], reference.y[:, -1], atol=1e-7)


@pytest.mark.parametrize("path", PROBLEMS, ids=[p.stem for p in PROBLEMS])
def test_every_bundled_problem_solves_and_passes_its_audit(path):
    problem = armopt.load_problem(path)
    plan = solve(problem)
    assert plan.success, plan.message
    assert plan.audit.max_violation <= 1e-6 * (1 + max(problem.limits.torque or (1.0,)))
    assert plan.replay_error < 2e-2
    assert np.all(np.isfinite(plan.tau))


def test_a_warm_start_crosses_hermite_simpsons_forms(basic):
    """A batch's searched points are solved in the separated form, its local ones in
    the compressed form (where compiled): a neighbour's plan in one form starts the
    other from its polynomials, and lands on the same optimum at once."""
    from armopt import results
    from armopt.planner import _warm_vector

    separated = basic.with_changes(transcription=replace(basic.transcription, form="separated", refine=False))
    compressed = basic.with_changes(transcription=replace(basic.transcription, form="compressed", refine=False))
    plan = solve(separated, mode="local")
    assert plan.success and not plan.structure.compressed and results.summary(plan)["form"] == "separated"
    built = nlp.build(armopt.planner.structure_of(compressed))
    assert built.structure.compressed and built.structure != plan.structure
    x0 = _warm_vector(plan, built, compressed)
    assert x0 is not None and x0.shape == (built.nx,)
    lbx, ubx = built.bounds(compressed)
    warm = armopt.run.run(built, built.pack(compressed, armopt.searchspace.base_winding(compressed), plan.duration), lbx, ubx, x0)
    assert warm.status == "optimal" and warm.iterations <= 3
    assert warm.f == pytest.approx(plan.cost, rel=1e-8)
    again = solve(compressed, mode="local", warm_start=plan)
    assert again.best_start == "warm start" and again.cost == pytest.approx(plan.cost, rel=1e-8)
    assert results.summary(again)["form"] == "compressed"
    # another NLP (another mesh) is no warm start
    other = nlp.build(armopt.planner.structure_of(compressed.with_changes(transcription=replace(compressed.transcription, intervals=40))))
    assert _warm_vector(plan, other, compressed) is None


def test_a_local_multi_start_begins_no_guess_after_its_budget_and_says_so(monkeypatch):
    """A sequence of 20 goals has 41 guesses, each up to one solve's cap: the
    multi-start begins none after LOCAL_BUDGET_S (the first runs whatever it is),
    and the plan says how many it left out."""
    from armopt import planner as planning

    problem = make_problem(duration={"free": True, "min": 0.5, "max": 2.0}, cost={"effort": 1.0, "time": 1.0},
                           transcription={"intervals": 12, "refine": False}, search={"mode": "local"})
    full = planning.solve(problem, workers=1)
    assert len(full.starts) > 1
    monkeypatch.setattr(planning, "LOCAL_BUDGET_S", -1.0)  # spent before the first guess
    for workers in (1, 2):
        cut = planning.solve(problem, workers=workers)
        assert len(cut.starts) == 1 and cut.starts[0].label == full.starts[0].label and cut.converged
        assert f"{len(full.starts) - 1} of the local multi-start's {len(full.starts)} guesses not begun" in " ".join(cut.warnings)
    assert not any("not begun" in w for w in full.warnings)
