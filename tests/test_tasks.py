"""Issue 17, part a: a payload at the tip, joint ranges and torque-rate limits.

The payload is checked against an independent solve written here (closed-form
dynamics with the payload's terms, Hermite-Simpson in separated form, IPOPT);
the ranges and rates densely on the plan's own polynomials, and the search's
classes against the ranges.
"""

import math

import casadi as ca
import numpy as np
import pytest
import yaml

import armopt
from armopt import searchspace
from armopt.errors import ProblemError
from armopt.problem import parse_problem

from conftest import ROOT, make_problem

#: the basic reach on its uniform mesh: the independent solve below uses the same one
UNIFORM = {"transcription": {"method": "hermite-simpson", "intervals": 50, "refine": False}, "search": {"mode": "local"}}


def _closed_form_ode(arm_values, x, tau):
    """xdot of a two-link arm with absolute angles and absolute actuation (S = I),
    M, c, G written out with a payload (mp at the tip, Ip about its centre)."""
    l1, l2, m1, m2, g, mp, ip = arm_values
    q1, q2, qd1, qd2 = x[0], x[1], x[2], x[3]
    s, c = ca.sin(q2 - q1), ca.cos(q2 - q1)
    coupling = (m2 / 2 + mp) * l1 * l2
    m11, m12, m22 = (m1 / 3 + m2 + mp) * l1**2, coupling * c, (m2 / 3 + mp) * l2**2 + ip
    rhs1 = tau[0] + coupling * s * qd2**2 - (m1 / 2 + m2 + mp) * g * l1 * ca.cos(q1)
    rhs2 = tau[1] - coupling * s * qd1**2 - (m2 / 2 + mp) * g * l2 * ca.cos(q2)
    det = m11 * m22 - m12**2
    return ca.vertcat(qd1, qd2, (m22 * rhs1 - m12 * rhs2) / det, (m11 * rhs2 - m12 * rhs1) / det)


def _independent_hermite_simpson(problem, payload_mass=0.0, rate=None, q2_max=None, intervals=50):
    """The minimum of the integral of tau^T tau by Hermite-Simpson (separated form:
    node and midpoint states and torques, torques quadratic per interval, Simpson's
    rule), from rest to rest in the problem's fixed duration, optionally with
    ``|d tau/dt| <= rate`` at both ends of every interval (the rate of a quadratic
    is linear, so its ends bound it) and ``q2 <= q2_max`` on the cubic Hermite
    through the nodes, by its Bezier control points ``x_k + h f_k / 3`` and
    ``x_k+1 - h f_k+1 / 3`` (the curve lies in their hull). Returns (effort, node torques)."""
    arm = problem.arm
    values = [*arm.lengths, *arm.masses, arm.gravity, payload_mass, 0.0]
    N, T = intervals, problem.duration.value
    h = T / N
    opti = ca.Opti()
    X, U = opti.variable(4, N + 1), opti.variable(2, N + 1)
    Xm, Um = opti.variable(4, N), opti.variable(2, N)
    effort = 0
    for k in range(N):
        fk, fn = _closed_form_ode(values, X[:, k], U[:, k]), _closed_form_ode(values, X[:, k + 1], U[:, k + 1])
        fm = _closed_form_ode(values, Xm[:, k], Um[:, k])
        opti.subject_to(Xm[:, k] == (X[:, k] + X[:, k + 1]) / 2 + h / 8 * (fk - fn))
        opti.subject_to(X[:, k + 1] == X[:, k] + h / 6 * (fk + 4 * fm + fn))
        effort += h / 6 * (ca.sumsqr(U[:, k]) + 4 * ca.sumsqr(Um[:, k]) + ca.sumsqr(U[:, k + 1]))
        if q2_max is not None:
            opti.subject_to(X[1, k + 1] <= q2_max)
            opti.subject_to(X[1, k] + h * fk[1] / 3 <= q2_max)
            opti.subject_to(X[1, k + 1] - h * fn[1] / 3 <= q2_max)
        if rate is not None:
            for slope in (-3 * U[:, k] + 4 * Um[:, k] - U[:, k + 1], U[:, k] - 4 * Um[:, k] + 3 * U[:, k + 1]):
                opti.subject_to(opti.bounded(-np.array(rate) * h, slope, np.array(rate) * h))
    start, goal = np.array([*problem.start.q, 0, 0]), np.array([*problem.goal.q, 0, 0])
    opti.subject_to(X[:, 0] == start)
    opti.subject_to(X[:, N] == goal)
    s = np.linspace(0, 1, N + 1)
    opti.set_initial(X, np.outer(start, 1 - s) + np.outer(goal, s))
    opti.set_initial(Xm, np.outer(start, 1 - (s[:-1] + 0.5 / N)) + np.outer(goal, s[:-1] + 0.5 / N))
    opti.minimize(effort)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "tol": 1e-12})
    solution = opti.solve()
    return float(solution.value(effort)), np.asarray(solution.value(U)).T


# ---------------------------------------------------------------------- payload
def test_a_payload_on_the_basic_reach_agrees_with_an_independent_solve_and_raises_the_effort_as_it_predicts():
    bare = make_problem(**UNIFORM)
    loaded = make_problem(arm={"payload": {"mass": 0.5}}, **UNIFORM)
    plan_bare, plan_loaded = armopt.solve(bare), armopt.solve(loaded)
    assert plan_bare.success and plan_loaded.success
    effort_bare, _ = _independent_hermite_simpson(bare, 0.0)
    effort_loaded, torques = _independent_hermite_simpson(bare, 0.5)
    assert plan_loaded.effort == pytest.approx(effort_loaded, rel=1e-6)
    assert plan_bare.effort == pytest.approx(effort_bare, rel=1e-6)
    # The rise the payload costs: large, and the same in both computations.
    rise = plan_loaded.effort - plan_bare.effort
    assert rise > 0.5 * effort_bare
    assert rise == pytest.approx(effort_loaded - effort_bare, rel=1e-6)
    np.testing.assert_allclose(plan_loaded.tau, torques, rtol=0, atol=1e-4 * np.abs(torques).max())
    # The plan's audit integrates the same (loaded) dynamics: it holds them.
    assert plan_loaded.audit.verdict == "ok"


def test_a_payload_changes_statics_and_the_summary_reports_it():
    loaded = armopt.Arm(payload=(0.5, 0.01))
    q = np.array([0.3, 1.1])
    # Holding torque: the tip mass's weight mp g at horizontal lever arms l1 cos q1, l2 cos q2.
    extra = loaded.gravity_torques(q) - armopt.Arm().gravity_torques(q)
    np.testing.assert_allclose(extra, 0.5 * 9.81 * np.cos(q), rtol=1e-12)
    # Its inertia about its centre turns with link 2 only.
    np.testing.assert_allclose(loaded.mass_matrix(q) - armopt.Arm(payload=(0.5, 0.0)).mass_matrix(q), [[0, 0], [0, 0.01]], atol=1e-14)
    with pytest.raises(ValueError, match="payload"):
        armopt.Arm(payload=(-1.0, 0.0))


def test_the_plant_payload_is_the_tracked_plants_alone(tmp_path):
    from armopt import controllers as ctl
    from armopt.tracking import track

    problem = armopt.load_problem(ROOT / "problems" / "payload_mismatch.yaml")
    assert problem.arm.payload == (0.0, 0.0)
    assert dict(problem.tracking.plant)["payload"] == (0.5, 0.0)
    plan = armopt.solve(problem)
    results = {r.kind + r.label: r for r in track(plan)}
    calm = {r.kind + r.label: r for r in track(plan, plant=problem.arm)}
    # The unplanned load degrades every controller: the plan, its feedforward and
    # the controllers' model are the bare arm's.
    for label, result in results.items():
        assert result.rms_error_m > 1.5 * calm[label].rms_error_m, label
    # Computed torque settles where its model's force balances the load's weight:
    # u = M(q) Kp (q_goal - q) + G(q) against the plant's G(q) + mp g (l1 cos q1, l2 cos q2),
    # solved here by fixed-point iteration. The load slows the loop (its model's
    # gains act on a heavier arm), so the run settles for 6 s to converge.
    arm, kp, mp = problem.arm, 100.0, 0.5
    q_goal = plan.q[-1]
    q = q_goal.copy()
    for _ in range(100):
        q = q_goal - np.linalg.solve(kp * arm.mass_matrix(q), mp * arm.gravity * np.array(arm.lengths) * np.cos(q))
    predicted = np.linalg.norm(arm.fk(q) - arm.fk(q_goal))
    (computed,) = track(plan, [ctl.ComputedTorque(kp=(kp, kp), kd=(20.0, 20.0))], settle=6.0)
    assert computed.final_error_m == pytest.approx(predicted, rel=1e-6)
    assert predicted > 0.05  # [m]: what an unmodelled half kilogram costs it


# ---------------------------------------------------------------------- joint ranges
def _dense_states(plan, per_interval=200):
    return plan.trajectory.state(plan.trajectory.sample(per_interval))


@pytest.mark.parametrize("method", ["trapezoidal", "hermite-simpson", "radau"])
def test_joint_ranges_hold_between_the_nodes_and_bind(method):
    free = armopt.solve(make_problem(transcription={"method": method, "intervals": 30}))
    peak = _dense_states(free)[:, 1].max()  # q2 swings past its goal value on the way
    high = 0.5 * (peak + armopt.load_problem(ROOT / "problems" / "reach.yaml").goal.q[1])
    plan = armopt.solve(make_problem(limits={"angles": [[-3.0, 3.0], [-1.0, high]]}, transcription={"method": method, "intervals": 30}))
    assert plan.success
    q = _dense_states(plan)[:, :2]
    # IPOPT may relax a bound by 1e-8 of its size (bound_relax_factor), no more
    assert q[:, 1].max() <= high + 1e-8 * max(1.0, high)
    # Active: the range binds. The hull of the Bernstein coefficients lies around
    # the polynomial, so at a bound the polynomial itself may stay a little inside.
    assert q[:, 1].max() == pytest.approx(high, abs=5e-3)
    assert plan.cost > free.cost * (1 + 1e-4)
    assert plan.audit.violations["angles"] <= plan.audit.thresholds["angles"]


def test_a_binding_joint_range_agrees_with_an_independent_solve():
    problem = make_problem(limits={"angles": [[-3.0, 3.0], [-1.0, 3.0]]}, **UNIFORM)
    plan = armopt.solve(problem)
    free_effort, _ = _independent_hermite_simpson(problem, 0.0)
    effort, torques = _independent_hermite_simpson(problem, 0.0, q2_max=3.0)
    assert effort > free_effort * (1 + 1e-4)  # it binds (q2 peaks at 3.15 rad without it)
    assert plan.effort == pytest.approx(effort, rel=1e-6)
    np.testing.assert_allclose(plan.tau, torques, rtol=0, atol=1e-4 * np.abs(torques).max())


def test_no_class_crossing_a_joint_range_is_returned():
    data = yaml.safe_load((ROOT / "problems" / "horizontal.yaml").read_text())
    data["search"] = {"starts": 12}  # the structured starts: every allowed class's straight guess first
    unlimited = parse_problem(data)
    best = armopt.solve(unlimited)
    # The best class winds link 2 a full turn beyond its nearest goal angle ...
    assert best.winding == (0, 1) and best.q[-1, 1] > 2 * math.pi
    # ... which a range on q2 forbids; q1's range allows two of its turns.
    data["limits"] = {"angles": [[-4.0, 4.0], [-3.2, 4.0]]}
    limited = parse_problem(data)
    classes = searchspace.winding_classes(limited)
    assert classes and all(-3.2 <= searchspace.goal_state(limited, c)[1] <= 4.0 for c in classes)
    assert (0, 1) not in classes
    plan = armopt.solve(limited)
    assert plan.success and plan.winding != (0, 1)
    q = _dense_states(plan)[:, :2]
    assert q[:, 0].min() >= -4.0 - 1e-9 and q[:, 0].max() <= 4.0 + 1e-9
    assert q[:, 1].min() >= -3.2 - 1e-9 and q[:, 1].max() <= 4.0 + 1e-9
    # Not one start was screened in a class outside the ranges.
    assert plan.starts and all("class +0,+1," not in start.label for start in plan.starts)
    assert any("class +0,+1," in start.label for start in best.starts)
    for optimum in plan.search.optima:
        goal = searchspace.goal_state(limited, np.array(optimum.winding) + np.array(searchspace.base_winding(limited)))
        assert -3.2 <= goal[1] <= 4.0 and -4.0 <= goal[0] <= 4.0
    assert plan.cost > best.cost


def test_a_range_that_excludes_the_nearest_class_moves_the_local_solve_to_an_allowed_one():
    # The goal's q1 = 1.05 rad; a range [3, 9] admits only q1 + 2 pi = 7.33.
    data = yaml.safe_load((ROOT / "problems" / "reach.yaml").read_text())
    data.update(start={"q": [3.5, 4.0]}, limits={"angles": [[3.0, 9.0], [0.0, 9.0]]}, search={"mode": "local"})
    problem = parse_problem(data)
    winding = searchspace.base_winding(problem)
    goal = searchspace.goal_state(problem, winding)
    assert 3.0 <= goal[0] <= 9.0 and 0.0 <= goal[1] <= 9.0
    plan = armopt.solve(problem)
    assert plan.success
    np.testing.assert_allclose(plan.q[-1], goal[:2], atol=1e-9)


# ---------------------------------------------------------------------- torque rate
@pytest.mark.parametrize("method, degree", [("trapezoidal", None), ("hermite-simpson", None), ("radau", 3), ("radau", 2)])
def test_the_torque_rate_holds_densely_and_binds(method, degree):
    rate = 30.0
    transcription = {"method": method, "intervals": 40, **({"degree": degree} if degree else {})}
    free = armopt.solve(make_problem(transcription=transcription))
    plan = armopt.solve(make_problem(limits={"torque_rate": [rate, rate]}, transcription=transcription))
    assert plan.success
    # Central differences of the torque polynomial inside every interval, at 50
    # points each (an independent look at the slope of what the plan returns).
    breaks = plan.trajectory.torque_poly.breaks
    h = np.diff(breaks)
    s = np.linspace(0.01, 0.99, 50)
    t = (breaks[:-1, None] + h[:, None] * s[None, :]).ravel()
    step = 1e-6 * h.min()
    slope = (plan.trajectory.torque(t + step) - plan.trajectory.torque(t - step)) / (2 * step)
    assert np.abs(slope).max() <= rate * (1 + 1e-5)
    assert np.abs(slope).max() >= rate * (1 - 1e-2)  # active
    # The torque is continuous at the nodes (else its rate would be unbounded there;
    # Radau's is only with the limit, through its node torque u0).
    ends = np.array([plan.trajectory.torque_poly(np.array([b - 1e-12 * breaks[-1], b]))[0] for b in breaks[1:-1]])
    starts = plan.trajectory.torque(breaks[1:-1])
    np.testing.assert_allclose(ends, starts, atol=1e-6)
    assert plan.audit.violations["torque_rate"] <= plan.audit.thresholds["torque_rate"]
    assert plan.cost > free.cost * 1.01
    free_rate = np.abs(np.diff(free.tau, axis=0) / np.diff(free.t)[:, None]).max()
    assert free_rate > 1.2 * rate  # the unlimited plan breaks it


def test_hermite_simpson_and_radau_find_the_same_rate_limited_optimum():
    # Two transcriptions of one continuous problem (Radau's torque made continuous
    # for the limit): their optima differ by their discretisation errors only
    # (orders 4 and 5; at N = 40 a few parts in a million).
    costs = {}
    for method, degree in (("hermite-simpson", None), ("radau", 3)):
        transcription = {"method": method, "intervals": 40, "refine": False, **({"degree": degree} if degree else {})}
        costs[method] = armopt.solve(make_problem(limits={"torque_rate": [30.0, 30.0]}, transcription=transcription)).cost
    assert costs["radau"] == pytest.approx(costs["hermite-simpson"], rel=1e-5)


def test_the_torque_rate_optimum_agrees_with_an_independent_solve():
    rate = 30.0
    problem = make_problem(limits={"torque_rate": [rate, rate]}, **UNIFORM)
    plan = armopt.solve(problem)
    effort, torques = _independent_hermite_simpson(problem, 0.0, rate=(rate, rate))
    assert plan.effort == pytest.approx(effort, rel=1e-6)
    np.testing.assert_allclose(plan.tau, torques, rtol=0, atol=1e-4 * np.abs(torques).max())


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "changes, key",
    [
        ({"limits": {"angles": [[-3, 3]]}}, "limits.angles"),
        ({"limits": {"angles": [[-3, 3], [-3, 3, 4]]}}, "limits.angles[1]"),
        ({"limits": {"angles": [[3, -3], [-3, 3]]}}, "limits.angles[0]"),
        ({"limits": {"angles": [[-3, float("nan")], [-3, 3]]}}, "limits.angles[0][1]"),
        ({"limits": {"angles": [[-3, float("inf")], [-3, 3]]}}, "limits.angles[0][1]"),
        ({"limits": {"angles": "wide"}}, "limits.angles"),
        ({"limits": {"angles": [[-3, 3], [1.0, 3.0]]}}, "start.xy"),  # the start's q2 = 0.37
        ({"limits": {"angles": [[-3, 3], [-3, 2.0]]}}, "goal.xy"),  # the goal's q2 = 2.68, -3.6: neither inside
        ({"limits": {"torque_rate": [100, -1]}}, "limits.torque_rate[1]"),
        ({"limits": {"torque_rate": [0, 100]}}, "limits.torque_rate[0]"),
        ({"limits": {"torque_rate": [100]}}, "limits.torque_rate"),
        ({"limits": {"torque_rate": [100, float("nan")]}}, "limits.torque_rate[1]"),
        ({"limits": {"torque_rate": [100, 100]}, "transcription": {"method": "radau", "degree": 1}}, "limits.torque_rate"),
        ({"arm": {"payload": {"mass": -0.5}}}, "arm.payload.mass"),
        ({"arm": {"payload": {"mass": float("inf")}}}, "arm.payload.mass"),
        ({"arm": {"payload": {"weight": 0.5}}}, "arm.payload.weight"),
        ({"arm": {"payload": 0.5}}, "arm.payload"),
        ({"arm": {"payload": {"inertia": -1.0}}}, "arm.payload.inertia"),
        ({"tracking": {"plant": {"payload": {"mass": "heavy"}}}}, "tracking.plant.payload.mass"),
    ],
)
def test_bad_values_are_one_line_naming_the_key(changes, key):
    with pytest.raises(ProblemError) as error:
        make_problem(**changes)
    message = str(error.value)
    assert "\n" not in message and f": {key}: " in message, message


def test_the_cli_check_refuses_bad_limits_with_one_line_and_exit_2(tmp_path):
    import subprocess
    import sys

    data = yaml.safe_load((ROOT / "problems" / "reach.yaml").read_text())
    data["limits"] = {"angles": [[1, -1], [-3, 3]]}
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    run = subprocess.run([sys.executable, "-m", "armopt", "check", str(path)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "limits.angles[0]" in lines[0] and "Traceback" not in run.stderr
