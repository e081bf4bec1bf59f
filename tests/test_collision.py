"""Whole-arm collision avoidance (issue 12): the exact distances against closed
forms, the loader's input errors, the planner's plans against an independent
solve, tunnelling between the points, and what a floor does to a swing."""

import dataclasses
import math
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from armopt import dynamics, geometry, nlp
from armopt.audit import CLEARANCE_TOLERANCE, audit
from armopt.errors import ProblemError
from armopt.planner import solve, structure_of
from armopt.run import run
from armopt.problem import Obstacle, load_problem
from armopt.searchspace import Guess, _goal_state

from conftest import PROBLEMS, ROOT, make_problem

POST = {"center": [0.1, 0.5], "radius": 0.1}  # in the forearm's way on the basic reach
RADIUS = [0.05, 0.04]


def circle(center, radius):
    return Obstacle(center=tuple(center), radius=radius)


# ---------------------------------------------------------------------- geometry
def test_segment_circle_distance_closed_forms():
    a, b = np.array([[0.0, 0.0]]), np.array([[2.0, 0.0]])
    # beside the middle: the perpendicular distance; beyond an end: the distance to it
    assert geometry.segment_distance(a, b, 0.0, circle([1.0, 1.0], 0.5))[0][0] == pytest.approx(0.5, abs=1e-15)
    assert geometry.segment_distance(a, b, 0.0, circle([3.0, 1.0], 0.5))[0][0] == pytest.approx(math.sqrt(2) - 0.5, abs=1e-15)
    # the capsule's radius comes off; through the circle: minus the penetration depth
    assert geometry.segment_distance(a, b, 0.1, circle([1.0, 1.0], 0.5))[0][0] == pytest.approx(0.4, abs=1e-15)
    assert geometry.segment_distance(a, b, 0.0, circle([1.0, 0.2], 0.5))[0][0] == pytest.approx(-0.3, abs=1e-15)
    # the nearest point on the circle
    _, point = geometry.segment_distance(a, b, 0.0, circle([1.0, 1.0], 0.5))
    np.testing.assert_allclose(point[0], [1.0, 0.5], atol=1e-15)


def test_box_corners_and_distances_closed_forms():
    box = Obstacle.box((0.0, 0.0), (2.0, 1.0))
    np.testing.assert_allclose(geometry.box_corners(box), [[1, 0.5], [-1, 0.5], [-1, -0.5], [1, -0.5]], atol=1e-15)
    turned = Obstacle.box((1.0, 2.0), (2.0, 1.0), math.pi / 2)
    np.testing.assert_allclose(sorted(map(tuple, geometry.box_corners(turned))), [(0.5, 1.0), (0.5, 3.0), (1.5, 1.0), (1.5, 3.0)], atol=1e-14)
    far = lambda a, b: geometry.segment_distance(np.array([a]), np.array([b]), 0.0, box)[0][0]  # noqa: E731
    assert far([2.0, 1.5], [3.0, 3.0]) == pytest.approx(math.sqrt(2), abs=1e-15)  # corner to corner
    assert far([-3.0, 1.0], [3.0, 1.0]) == pytest.approx(0.5, abs=1e-15)  # along the top face
    assert far([0.0, 3.0], [1.5, 0.5]) == pytest.approx(far([1.5, 0.5], [0.0, 3.0]))
    # a corner nearest the segment's middle: the corner's distance to the line
    assert far([2.0, 0.0], [0.0, 2.0]) == pytest.approx(abs(1 + 0.5 - 2) / math.sqrt(2), abs=1e-15)
    # through the middle: the shortest way out is up or down by half the height
    assert far([-3.0, 0.0], [3.0, 0.0]) == pytest.approx(-0.5, abs=1e-15)
    # a diamond (45 degrees) and a point below its lowest corner
    diamond = Obstacle.box((0.0, 0.0), (1.0, 1.0), math.pi / 4)
    assert geometry.point_distance([[0.0, -1.0]], diamond)[0] == pytest.approx(1 - math.sqrt(0.5), abs=1e-15)


@given(
    st.tuples(*[st.floats(-2, 2)] * 4),
    st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.1, 1), st.floats(0.1, 1), st.floats(-3.2, 3.2)),
)
def test_box_distance_equals_dense_sampling(segment, box):
    """The closed form against the nearest of 4001 points along the segment (each
    point to the box by clamping in the box's frame), where they are apart."""
    cx, cy, w, h, angle = box
    obstacle = Obstacle.box((cx, cy), (w, h), angle)
    a, b = np.array(segment[:2]), np.array(segment[2:])
    distance = geometry.segment_distance(a[None], b[None], 0.0, obstacle)[0][0]
    s = np.linspace(0, 1, 4001)[:, None]
    points = a + s * (b - a)
    c, si = math.cos(angle), math.sin(angle)
    local = (points - [cx, cy]) @ np.array([[c, -si], [si, c]])
    sampled = np.linalg.norm(local - np.clip(local, [-w / 2, -h / 2], [w / 2, h / 2]), axis=1).min()
    if sampled > 0:
        assert distance == pytest.approx(sampled, abs=np.linalg.norm(b - a) / 4000 + 1e-12)
        assert distance <= sampled + 1e-12
    else:
        assert distance <= 1e-12


def test_wall_distance_closed_forms():
    floor = Obstacle.wall((0.0, -0.5), (0.0, 2.0))  # the normal is normalised
    assert floor.normal == (0.0, 1.0)
    assert geometry.segment_distance([[0.0, 0.0]], [[1.0, 1.0]], 0.1, floor)[0][0] == pytest.approx(0.4, abs=1e-15)
    slope = Obstacle.wall((1.0, 0.0), (1.0, 1.0))  # free side: x + y >= 1
    assert geometry.point_distance([[0.0, 0.0]], slope)[0] == pytest.approx(-1 / math.sqrt(2), abs=1e-15)
    assert geometry.point_distance([[2.0, 2.0]], slope)[0] == pytest.approx(3 / math.sqrt(2), abs=1e-15)


def test_arm_clearance_is_the_nearest_capsule():
    """A stretched arm along x beside a circle: link 2's gap, not the tip's."""
    problem = make_problem(arm={"link_radius": [0.05, 0.03]}, obstacles=[{"center": [1.5, 0.5], "radius": 0.2}])
    q = np.array([[0.0, 0.0]])
    found = geometry.clearances(problem, q)[0, :, 0]
    np.testing.assert_allclose(found, [math.hypot(0.5, 0.5) - 0.2 - 0.05, 0.5 - 0.2 - 0.03], atol=1e-15)
    assert geometry.clearance(problem, q)[0] == pytest.approx(0.27, abs=1e-15)
    contact = geometry.closest(problem, q, [0.25])
    assert (contact.body, contact.obstacle, contact.time) == ("link 2", 0, 0.25)
    np.testing.assert_allclose(contact.point, [1.5, 0.3], atol=1e-15)
    tip_only = problem.with_changes(collision="end-effector")
    assert geometry.clearance(tip_only, q)[0] == pytest.approx(math.hypot(0.5, 0.5) - 0.2, abs=1e-15)


def test_link1_cannot_turn_across_an_obstacle_within_its_reach():
    problem = make_problem(obstacles=[{"center": [0.45, 0.35], "radius": 0.1}])  # at angle 0.66 rad, 0.57 m out
    assert not geometry.link1_sweep_clear(problem, -1.3, 1.05)
    assert geometry.link1_sweep_clear(problem, -1.3, 1.05 - 2 * math.pi)  # the long way round
    assert geometry.link1_sweep_clear(problem.with_changes(collision="end-effector"), -1.3, 1.05)


# ---------------------------------------------------------------------- input errors
GOOD = "arm: {lengths: [1, 1], masses: [1, 1]}\nstart: {xy: [1.2, -0.6]}\ngoal: {xy: [-0.4, 1.3]}\nduration: 1.0\n"


@pytest.mark.parametrize(
    "extra, message",
    [
        # link 1 of the goal passes through it (the tip is clear): the old obstacle.yaml
        ("obstacles: [{center: [0.3, 0.45], radius: 0.2}]\n", "goal.xy: link 1 (radius 0 m) collides with obstacles[0] (clearance -0.166 m)"),
        ("obstacles: [{center: [1.2, -0.6], radius: 0.1}]\n", "start.xy: the end effector at (1.2, -0.6) lies inside obstacles[0]"),
        ("obstacles: [{shape: wall, point: [0, -0.9], normal: [0, 1]}]\n", "start.xy: link 1 (radius 0 m) collides with obstacles[0]"),
        ("obstacles: [{shape: box, center: [0.1, 0], size: [0.3, 0.3]}]\n", "obstacles[0].center: the obstacle covers the arm's base (0, 0)"),
        ("obstacles: [{shape: wall, point: [0, 0.5], normal: [0, 1]}]\n", "obstacles[0].point: the obstacle covers the arm's base (0, 0)"),
        ("obstacles: [{shape: box, center: [1, 1], size: [0.3, 0]}]\n", "obstacles[0].size[1]: must be > 0, got 0"),
        ("obstacles: [{shape: box, center: [1, 1], size: [-0.3, 0.2]}]\n", "obstacles[0].size[0]: must be > 0, got -0.3"),
        ("obstacles: [{center: [1, 1], radius: -0.2}]\n", "obstacles[0].radius: must be > 0, got -0.2"),
        ("obstacles: [{shape: wall, point: [0, -1.5], normal: [0, 0]}]\n", "obstacles[0].normal: must not be zero"),
        ("obstacles: [{shape: wall, point: [0, -1.5], normal: [0, 1], radius: 1}]\n", "obstacles[0].radius: unknown key"),
        ("obstacles: [{shape: cone, center: [1, 1]}]\n", "obstacles[0].shape: expected one of circle, box, wall"),
        ("collision: links\n", "collision: expected one of arm, end-effector"),
    ],
)
def test_bad_obstacles_are_input_errors(tmp_path, extra, message):
    path = tmp_path / "bad.yaml"
    path.write_text(GOOD + extra)
    with pytest.raises(ProblemError) as error:
        load_problem(path)
    assert str(error.value).startswith(f"{path}: {message}")
    assert "\n" not in str(error.value)


def test_link_radius_errors_and_the_cli_exit_code(tmp_path):
    path = tmp_path / "thick.yaml"
    path.write_text(GOOD.replace("masses: [1, 1]}", "masses: [1, 1], link_radius: [0.05, -0.01]}"))
    with pytest.raises(ProblemError, match=r"arm\.link_radius\[1\]: must be >= 0"):
        load_problem(path)
    # a radius alone can put the start in collision: the wall is 0.1 below link 1's elbow
    path.write_text(
        GOOD.replace("masses: [1, 1]}", "masses: [1, 1], link_radius: [0.15, 0.0]}")
        + "obstacles: [{shape: wall, point: [0, -1.06], normal: [0, 1]}]\n"
    )
    command = [sys.executable, "-m", "armopt", "solve", str(path), "--out", str(tmp_path / "out")]
    done = subprocess.run(command, capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 2
    lines = [line for line in (done.stdout + done.stderr).splitlines() if line.strip()]
    assert len(lines) == 1 and f"{path}: start.xy: link 1 (radius 0.15 m) collides with obstacles[0]" in lines[0]


# ---------------------------------------------------------------------- plans
def dense_clearance(plan) -> float:
    t = plan.trajectory.sample(100)
    return float(geometry.clearance(plan.problem, plan.trajectory.state(t)[:, :2]).min())


@pytest.mark.parametrize("path", [p for p in PROBLEMS if load_problem(p).obstacles], ids=lambda p: p.stem)
def test_every_bundled_obstacle_problem_clears_densely(path):
    """Denser than the audit (100 samples per interval); the local search, since
    tests/test_planner.py already runs the default global one on every file."""
    plan = solve(load_problem(path), mode="local")
    assert plan.success, plan.message
    assert dense_clearance(plan) >= -CLEARANCE_TOLERANCE
    assert plan.audit.clearance >= -CLEARANCE_TOLERANCE


def test_whole_arm_costs_more_than_the_tip_alone():
    """On obstacle.yaml the tip-only plan's forearm sweeps through the post; the
    whole-arm plan goes round it, touching it, and pays for that."""
    problem = load_problem(ROOT / "problems" / "obstacle.yaml")
    arm = solve(problem, mode="local")
    tip = solve(problem.with_changes(collision="end-effector"), mode="local")
    assert arm.success and tip.success
    assert geometry.clearance(problem, tip.trajectory.state(tip.trajectory.sample(40))[:, :2]).min() < -0.1
    assert arm.cost > tip.cost * 1.02
    # the post is in contact: the constraint is active, and not conservative by more than the inflation
    margin = max(max(m) for m in arm.obstacle_margins)
    assert -CLEARANCE_TOLERANCE <= arm.audit.clearance <= margin + 5e-3
    assert arm.audit.contact.body == "link 2"


# Costs of the pre-issue-12 code (commit aabcd5c) on a tip-only problem with two
# circles, N = 20, implicit dynamics (that commit's default): the NLP from each
# guess, and the whole solve with its dense clearing. Measured with that
# commit's src on PYTHONPATH.
BEFORE = {
    ("ipopt", 0, (0.0, 0.0)): (112.56015602933344, 112.87210853437884),
    ("ipopt", 0, (0.8, -0.6)): (112.60327716485313, 112.87045519838264),
    ("ipopt", -1, (-0.5, 0.5)): (117.98496391894163, 117.98496391894163),
    ("fatrop", 0, (0.0, 0.0)): (112.60327716964565, 112.87045518987945),
    ("fatrop", -1, (-0.5, 0.5)): (117.98496391894085, 117.98496391894085),
}


@pytest.mark.parametrize("key", BEFORE, ids=[f"{s}-{w}-{b}" for s, w, b in BEFORE])
def test_end_effector_collision_reproduces_the_costs_before(key):
    solver, winding, bump = key
    problem = make_problem(
        duration=1.2,
        obstacles=[{"center": [0.3, 0.45], "radius": 0.2}, {"center": [-1.0, -1.0], "radius": 0.3}],
        collision="end-effector",
        # as before issue 12: no mesh refinement, and Hermite-Simpson's midpoints variables
        transcription={"intervals": 20, "dynamics": "implicit", "refine": False, "form": "separated"},
    )
    guess = Guess("before", 1.2, winding, bump)
    built = nlp.build(structure_of(problem, solver))
    lbx, ubx = built.bounds(problem)
    outcome = run(built, built.pack(problem, winding, 1.2), lbx, ubx, built.guess_vector(problem, guess))
    assert outcome.status == "optimal"
    assert outcome.f == pytest.approx(BEFORE[key][0], rel=1e-9)
    assert solve(problem, solver=solver, guess=guess).cost == pytest.approx(BEFORE[key][1], rel=1e-9)


def _opti_hermite_simpson(problem, plan, margins):
    """The same transcription and constraints, written out with casadi.Opti:
    Hermite-Simpson in separated form, the dynamics explicit, and for each link,
    circle and point (node or midpoint, not the goal) a separating line with
    |n| <= 1 that keeps the link at this point and at the next one at R + r + margin."""
    arm = problem.arm
    N, T = plan.intervals, plan.duration
    h = T / N
    p = arm.parameters
    S = ca.DM(arm.actuation_matrix)
    opti = ca.Opti()
    X, Xm = opti.variable(4, N + 1), opti.variable(4, N)
    U, Um = opti.variable(2, N + 1), opti.variable(2, N)

    def f(x, u):
        return ca.vertcat(x[2:], dynamics.forward_dynamics(x[:2], x[2:], ca.mtimes(S, u), p))

    def links(x):
        elbow = arm.lengths[0] * ca.vertcat(ca.cos(x[0]), ca.sin(x[0]))
        tip = elbow + arm.lengths[1] * ca.vertcat(ca.cos(x[1]), ca.sin(x[1]))
        return [[ca.DM.zeros(2), elbow], [elbow, tip]]

    effort = 0
    lines = []
    for k in range(N):
        fk, fm, fn = f(X[:, k], U[:, k]), f(Xm[:, k], Um[:, k]), f(X[:, k + 1], U[:, k + 1])
        opti.subject_to(Xm[:, k] == (X[:, k] + X[:, k + 1]) / 2 + h / 8 * (fk - fn))
        opti.subject_to(X[:, k + 1] == X[:, k] + h / 6 * (fk + 4 * fm + fn))
        effort += h / 6 * (ca.sumsqr(U[:, k]) + 4 * ca.sumsqr(Um[:, k]) + ca.sumsqr(U[:, k + 1]))
        for here, there in ((X[:, k], Xm[:, k]), (Xm[:, k], X[:, k + 1])):
            for body, r in enumerate(arm.link_radius):
                for j, obstacle in enumerate(problem.obstacles):
                    n = opti.variable(2)
                    opti.subject_to(ca.sumsqr(n) <= 1)
                    c = ca.DM(obstacle.center)
                    ends = links(here)[body] + links(there)[body][1 if body == 0 else 0 :]  # the base once
                    for end in ends:
                        opti.subject_to(ca.dot(n, end - c) >= obstacle.radius + r + margins[body][j])
                    lines.append((n, here, body, obstacle))
    opti.subject_to(X[:, 0] == problem.start.state)
    opti.subject_to(X[:, N] == np.concatenate([plan.q[-1], plan.qd[-1]]))  # the goal, in the plan's turn
    opti.minimize(effort)
    # start from the plan's own interpolant: the same local optimum, found again
    t = np.linspace(0, T, N + 1)
    tm = t[:-1] + h / 2
    opti.set_initial(X, plan.trajectory.state(t).T)
    opti.set_initial(Xm, plan.trajectory.state(tm).T)
    opti.set_initial(U, plan.trajectory.torque(t).T)
    opti.set_initial(Um, plan.trajectory.torque(tm).T)
    for n, here, body, obstacle in lines:
        q = opti.debug.value(here, opti.initial())[:2]
        _, a, b, _ = geometry.bodies(problem, q[None])[body]
        opti.set_initial(n, geometry.separating_line(a[0], b[0], obstacle)[0])
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "tol": 1e-10})
    return opti.solve()


def test_cost_agrees_with_an_independent_opti_solve():
    problem = load_problem(ROOT / "problems" / "obstacle.yaml")
    problem = problem.with_changes(transcription=dataclasses.replace(problem.transcription, intervals=20, refine=False, tolerance=1e-3))  # a uniform coarse mesh, as written out (its local error 7e-5 rad)
    plan = solve(problem, solver="ipopt", mode="local")
    assert plan.success and plan.method == "hermite-simpson"
    solution = _opti_hermite_simpson(problem, plan, plan.obstacle_margins)
    assert solution.stats()["return_status"] == "Solve_Succeeded"
    assert solution.value(solution.opti.f) == pytest.approx(plan.cost, rel=1e-6)


def test_a_tunnelling_plan_is_caught_by_the_dense_audit():
    """A 3 cm post in the forearm's sweep, on a coarse mesh, without the swept
    rows: the links keep out of it at every collocation point yet jump across
    it between two. The dense audit sees it, and solve never returns such a plan."""
    problem = make_problem(
        duration=1.2, obstacles=[{"center": [0.6, -0.2], "radius": 0.03}], transcription={"method": "trapezoidal", "intervals": 8}
    )
    structure = structure_of(problem, "ipopt")
    built = nlp.build(dataclasses.replace(structure, swept=False))
    lbx, ubx = built.bounds(problem)
    guess = Guess("straight", 1.2, -1)
    p = built.pack(problem, guess.winding, 1.2)
    outcome = run(built, p, lbx, ubx, built.guess_vector(problem, guess))
    assert outcome.status == "optimal"
    trajectory = built.trajectory(outcome.x, p, 1.2)
    at_points = geometry.clearance(problem, trajectory.state(np.linspace(0, 1.2, 9))[:, :2]).min()
    assert at_points >= -1e-7
    checked = audit(problem, trajectory, _goal_state(problem, guess.winding))
    assert checked.clearance < -0.01 and checked.violations["obstacle"] > 0.01
    assert checked.contact.body in ("link 1", "link 2")
    plan = solve(problem, mode="local")
    assert (not plan.success) or dense_clearance(plan) >= -CLEARANCE_TOLERANCE
    assert plan.success  # the swept rows and the dense clearing make it pass


def test_a_floor_makes_the_arm_fold():
    """A swing under the base: free, the arm hangs straight down on the way; with
    a floor its tip stays above it and the elbow bends much further."""
    problem = load_problem(ROOT / "problems" / "box_and_floor.yaml")
    free = solve(problem.with_changes(obstacles=()))
    floor = solve(problem.with_changes(obstacles=problem.obstacles[:1]))
    assert free.success and floor.success
    t_free, t_floor = free.trajectory.sample(40), floor.trajectory.sample(40)
    q_free, q_floor = free.trajectory.state(t_free)[:, :2], floor.trajectory.state(t_floor)[:, :2]
    wall = problem.obstacles[0].point[1]
    assert problem.arm.fk_many(q_free)[:, 1].min() < wall - 0.5  # free, the tip goes far below
    assert problem.arm.fk_many(q_floor)[:, 1].min() >= wall + problem.arm.link_radius[1] - CLEARANCE_TOLERANCE
    bend = lambda q: np.abs(np.remainder(q[:, 1] - q[:, 0] + np.pi, 2 * np.pi) - np.pi).max()  # noqa: E731
    assert bend(q_floor) > bend(q_free) + 0.8
    assert floor.cost > 5 * free.cost


@pytest.mark.parametrize("method", ["trapezoidal", "hermite-simpson", "radau"])
def test_both_solvers_agree_with_every_shape_and_scheme(method, capfd):
    """The separating lines keep fatrop's stage structure (no detection warnings)
    and both solvers find the same optimum, for circles, boxes and walls."""
    problem = make_problem(
        duration=1.2,
        arm={"link_radius": RADIUS},
        obstacles=[POST, {"shape": "box", "center": [1.45, 0.5], "size": [0.3, 0.2], "angle": 0.3}, {"shape": "wall", "point": [0, -1.1], "normal": [0.2, 1]}],
        transcription={"method": method, "intervals": 16},
    )
    guess = Guess("straight", 1.2, 0)
    ipopt, fatrop = (solve(problem, solver=s, guess=guess) for s in ("ipopt", "fatrop"))
    assert ipopt.success and fatrop.success, (ipopt.message, fatrop.message)
    if method != "radau":
        # Radau at N = 16 (measured): fatrop stalls at a dual infeasibility of 6e-7
        # at the right cost and IPOPT takes over; at N = 12, 20 and 24 it converges.
        assert fatrop.fallback is None, fatrop.fallback
    assert fatrop.cost == pytest.approx(ipopt.cost, rel=1e-8)
    assert min(dense_clearance(ipopt), dense_clearance(fatrop)) >= -CLEARANCE_TOLERANCE
    err = capfd.readouterr().err
    assert "Structure detection error" not in err and "WARNING" not in err, err
