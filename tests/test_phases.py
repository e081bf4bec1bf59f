"""Via points and goal sequences (issue 17, docs/phases.md): each point passed where
and when it should be, against the kinematics; the optimum against an independent
collocation written here with docs/model.md's closed-form dynamics; a sequence with
rests against the sum of its segments solved as independent reaches."""

import json
import math
import subprocess
import sys
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

import armopt
from armopt import ProblemError, nlp, planner
from armopt.problem import parse_problem

from conftest import ROOT

ARM = {"lengths": [1.0, 1.0], "masses": [1.0, 1.0], "gravity": 9.81}
START, GOAL = [1.2, -0.6], [-0.4, 1.3]


def via_problem(via, duration=1.0, intervals=40, refine=False, **extra):
    data = {"arm": ARM, "start": {"xy": START}, "goal": {"xy": GOAL}, "via": via, "duration": duration,
            "transcription": {"intervals": intervals, "refine": refine}, **extra}
    return parse_problem(data, source="<test>", default_name="via")


def tip(problem, plan, t):
    """End-effector position [m] and velocity [m/s] of the plan at time ``t``, by the kinematics (eqs. (FK), (J))."""
    (l1, l2), state = problem.arm.lengths, plan.trajectory.state([t])[0]
    q1, q2, qd1, qd2 = state
    xy = np.array([l1 * math.cos(q1) + l2 * math.cos(q2), l1 * math.sin(q1) + l2 * math.sin(q2)])
    velocity = np.array([-l1 * math.sin(q1) * qd1 - l2 * math.sin(q2) * qd2, l1 * math.cos(q1) * qd1 + l2 * math.cos(q2) * qd2])
    return xy, velocity


def test_a_via_point_is_passed_at_its_time():
    problem = via_problem([{"xy": [1.0, 0.9], "time": 0.5}])
    plan = armopt.solve(problem)
    assert plan.success, plan.message
    xy, _ = tip(problem, plan, 0.5)
    assert np.hypot(*(xy - [1.0, 0.9])) < 1e-6
    # and it is a real constraint: without it the path passes elsewhere at 0.5 s
    free = armopt.solve(problem.with_changes(via=()), mode="local")
    xy_free, _ = tip(problem, free, 0.5)
    assert np.hypot(*(xy_free - [1.0, 0.9])) > 0.05
    passed = plan.phases["via"][0]
    assert passed["time_s"] == pytest.approx(0.5, abs=1e-12) and passed["miss_m"] < 1e-6
    assert plan.cost > free.cost  # a constraint costs


def test_free_via_times_lie_inside_the_duration_in_their_order():
    via = [{"xy": [1.0, 0.9]}, {"xy": [0.2, 1.6], "velocity": [-1.0, 0.0]}]
    problem = via_problem(via, duration=1.5, intervals=60, refine=True)
    plan = armopt.solve(problem)
    assert plan.success, plan.message
    times = [v["time_s"] for v in plan.phases["via"]]
    assert 0.0 < times[0] < times[1] < plan.duration == pytest.approx(1.5)
    for point, t in zip(via, times):
        xy, velocity = tip(problem, plan, t)
        assert np.hypot(*(xy - point["xy"])) < 1e-6
        if "velocity" in point:
            assert np.hypot(*(velocity - point["velocity"])) < 1e-6
    # A free whole duration with a price on time: the planner's via time still lies inside it.
    timed = via_problem([{"xy": [1.0, 0.9], "time": 0.6}, {"xy": [0.2, 1.6]}], intervals=60,
                        duration={"free": True, "min": 0.8, "max": 3.0, "guess": 1.5}, cost={"time": 20.0})
    plan = armopt.solve(timed, starts=2)
    assert plan.success, plan.message
    first, second = (v["time_s"] for v in plan.phases["via"])
    assert first == pytest.approx(0.6, abs=1e-9) and 0.6 < second < plan.duration < 3.0
    assert np.hypot(*(tip(timed, plan, second)[0] - [0.2, 1.6])) < 1e-6


# ---------------------------------------------------------------------- an independent solve
def closed_form(q, qd, arm):
    """docs/model.md eqs. (M), (c), (G), written out here for CasADi symbols."""
    (l1, l2), (m1, m2), g = arm["lengths"], arm["masses"], arm["gravity"]
    s, c = ca.sin(q[1] - q[0]), ca.cos(q[1] - q[0])
    mass = ca.vertcat(ca.horzcat((m1 / 3 + m2) * l1**2, m2 * l1 * l2 / 2 * c), ca.horzcat(m2 * l1 * l2 / 2 * c, m2 * l2**2 / 3))
    bias = ca.vertcat(-(m2 * l1 * l2 / 2) * s * qd[1] ** 2, (m2 * l1 * l2 / 2) * s * qd[0] ** 2)
    gravity = ca.vertcat((m1 / 2 + m2) * g * l1 * ca.cos(q[0]), m2 * g * l2 / 2 * ca.cos(q[1]))
    return mass, bias, gravity


def independent_via_solve(arm, start_q, goal_q, via_xy, counts, duration, via_time=None):
    """Hermite-Simpson (separated form, Simpson's rule for the effort) over two runs
    of ``counts`` intervals, the via point as a node constraint at their junction:
    at ``via_time``, or at a time chosen by the solver when None. Absolute actuation."""
    opti = ca.Opti()
    N = sum(counts)
    X, U = opti.variable(4, N + 1), opti.variable(2, N + 1)
    XM, UM = opti.variable(4, N), opti.variable(2, N)
    T1 = opti.variable() if via_time is None else via_time
    steps = [T1 / counts[0]] * counts[0] + [(duration - T1) / counts[1]] * counts[1]

    def f(x, u):
        mass, bias, gravity = closed_form(x[:2], x[2:], arm)
        return ca.vertcat(x[2:], ca.solve(mass, u - bias - gravity))

    effort = 0
    for k in range(N):
        h = steps[k]
        fk, fn, fm = f(X[:, k], U[:, k]), f(X[:, k + 1], U[:, k + 1]), f(XM[:, k], UM[:, k])
        opti.subject_to(XM[:, k] == (X[:, k] + X[:, k + 1]) / 2 + h / 8 * (fk - fn))
        opti.subject_to(X[:, k + 1] == X[:, k] + h / 6 * (fk + 4 * fm + fn))
        effort += h / 6 * (ca.sumsqr(U[:, k]) + 4 * ca.sumsqr(UM[:, k]) + ca.sumsqr(U[:, k + 1]))
    (l1, l2) = arm["lengths"]
    q = X[:2, counts[0]]
    opti.subject_to(ca.vertcat(l1 * ca.cos(q[0]) + l2 * ca.cos(q[1]), l1 * ca.sin(q[0]) + l2 * ca.sin(q[1])) == ca.DM(via_xy))
    opti.subject_to(X[:, 0] == ca.DM([*start_q, 0, 0]))
    opti.subject_to(X[:, N] == ca.DM([*goal_q, 0, 0]))
    if via_time is None:
        opti.subject_to(opti.bounded(0.05, T1, duration - 0.05))
        opti.set_initial(T1, duration * counts[0] / N)
    s = np.linspace(0, 1, N + 1)
    opti.set_initial(X[:2, :], np.outer(start_q, 1 - s) + np.outer(goal_q, s))
    opti.set_initial(XM[:2, :], (np.outer(start_q, 1 - s) + np.outer(goal_q, s))[:, :-1])
    opti.minimize(effort)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "tol": 1e-12})
    solution = opti.solve()
    return float(solution.value(effort)), (float(solution.value(T1)) if via_time is None else via_time)


@pytest.mark.parametrize("via_time", [0.5, None], ids=["given time", "free time"])
def test_the_optimum_agrees_with_an_independent_collocation(via_time):
    point = {"xy": [1.0, 0.9]} | ({"time": via_time} if via_time is not None else {})
    problem = via_problem([point], intervals=40)
    plan = armopt.solve(problem)
    assert plan.success, plan.message
    node = plan.structure.junctions[0].node
    counts = (node, plan.structure.intervals - node)
    assert plan.winding == (0, 0)  # the independent solve ends at the goal's IK angles
    cost, passed = independent_via_solve(ARM, problem.start.q, problem.goal.q, [1.0, 0.9], counts, 1.0, via_time)
    assert plan.cost == pytest.approx(cost, rel=1e-6)
    assert plan.phases["via"][0]["time_s"] == pytest.approx(passed, abs=1e-5)


# ---------------------------------------------------------------------- sequences
PICK, PLACE = [1.3, 0.6], [-1.0, 0.9]


def sequence(dwell=0.3, hold=None, free=False, intervals=60, refine=False):
    goals = [
        {"xy": PICK, "duration": 1.0, "dwell": dwell},
        {"xy": PLACE, "duration": {"free": True, "min": 0.5, "max": 2.0, "guess": 1.0} if free else 1.0, "dwell": dwell},
        {"xy": START, "duration": 1.0, "hold": True},
    ]
    if hold is not None:
        for goal in goals[:2]:
            goal["hold"] = hold
    data = {"arm": ARM, "start": {"xy": START, "hold": True}, "goals": goals,
            "transcription": {"intervals": intervals, "refine": refine}}
    if free:
        data["cost"] = {"time": 20.0}
    return parse_problem(data, source="<test>", default_name="cycle")


def reach(start, goal, duration, intervals, start_hold, goal_hold, cost=None, starts=None):
    """One reach on a uniform mesh of ``intervals`` (the comparisons are at one mesh:
    no refinement, so the audit may call a plan inaccurate; the solver converged)."""
    data = {"arm": ARM, "start": {"xy": start, "hold": start_hold}, "goal": {"xy": goal, "hold": goal_hold},
            "duration": duration, "transcription": {"intervals": intervals, "refine": False}}
    if cost:
        data["cost"] = cost
    return armopt.solve(parse_problem(data, source="<test>", default_name="reach"), mode="local", starts=starts)


def holding_effort(xy, dwell):
    """dwell * |G(q)|^2 at the goal, G from docs/model.md eq. (G) (absolute actuation: tau = G)."""
    arm = armopt.Arm(**ARM)
    q1, q2 = arm.ik(xy, "positive")
    (l1, l2), (m1, m2), g = ARM["lengths"], ARM["masses"], ARM["gravity"]
    G = np.array([(m1 / 2 + m2) * g * l1 * math.cos(q1), m2 * g * l2 / 2 * math.cos(q2)])
    return dwell * float(G @ G), G


@pytest.fixture(scope="module")
def cycle():
    """The cycle from the nearest class's guess only (``starts=1``): every segment in its nearest class."""
    problem = sequence()
    return problem, armopt.solve(problem, starts=1)


def test_each_goal_is_reached_at_rest_at_its_segment_end(cycle):
    problem, plan = cycle
    assert plan.converged, plan.message
    segments = plan.phases["segments"]
    assert [s["goal"] for s in segments] == ["goals[0]", "goals[1]", "goals[2]"]
    for segment, goal in zip(segments, [PICK, PLACE, START]):
        xy, velocity = tip(problem, plan, segment["arrive_s"])
        assert np.hypot(*(xy - goal)) < 1e-6
        state = plan.trajectory.state([segment["arrive_s"]])[0]
        np.testing.assert_allclose(state[2:], 0.0, atol=1e-9)  # at rest
        if segment["dwell_s"]:
            during = np.linspace(segment["arrive_s"], segment["end_s"], 7)
            np.testing.assert_allclose(plan.trajectory.state(during), np.tile(state, (7, 1)), atol=1e-12)
            _, G = holding_effort(goal, 1.0)
            np.testing.assert_allclose(plan.trajectory.torque(during), np.tile(G, (7, 1)), atol=1e-6)
            # arriving and leaving with the holding torque: no step at either end of the rest
            for t in (segment["arrive_s"], segment["end_s"]):
                np.testing.assert_allclose(plan.trajectory.torque([t - 1e-9, t + 1e-9]), np.tile(G, (2, 1)), atol=1e-5)
    assert [s["start_s"] for s in segments[1:]] == pytest.approx([s["end_s"] for s in segments[:-1]])
    assert plan.duration == pytest.approx(3.0 + 2 * 0.3)
    assert sum(s["cost"] for s in segments) == pytest.approx(plan.cost, rel=1e-12)


def test_a_cycle_with_rests_costs_the_sum_of_its_reaches_solved_independently(cycle):
    """A rest at each goal (at rest, zero acceleration) fixes the state and the torque
    there, so the segments decouple: the cycle's optimum is the sum of three
    independent reaches with holds at their ends, plus the rests' closed-form effort."""
    problem, plan = cycle
    counts = np.diff([0] + [j.node for j in plan.structure.junctions] + [plan.structure.intervals])
    legs = [(START, PICK, True), (PICK, PLACE, True), (PLACE, START, True)]
    reaches = [reach(a, b, 1.0, int(n), start_hold=True, goal_hold=hold) for (a, b, hold), n in zip(legs, counts)]
    assert all(r.converged for r in reaches)
    rests = holding_effort(PICK, 0.3)[0] + holding_effort(PLACE, 0.3)[0]
    assert plan.cost == pytest.approx(sum(r.cost for r in reaches) + rests, rel=1e-6)
    for segment, single, dwell_goal in zip(plan.phases["segments"], reaches, [PICK, PLACE, None]):
        rest = holding_effort(dwell_goal, 0.3)[0] if dwell_goal else 0.0
        assert segment["cost"] == pytest.approx(single.cost + rest, rel=1e-6)


def test_without_rests_the_segments_couple_between_the_independent_bounds():
    """With no dwell and no hold a goal is a via point at rest: the torque is continuous
    but free there. So the cycle costs no more than the reaches that must arrive and
    leave with the holding torque, and no less than reaches whose torque may jump."""
    problem = sequence(dwell=0.0, hold=False)
    plan = armopt.solve(problem, starts=1)
    assert plan.converged, plan.message
    counts = np.diff([0] + [j.node for j in plan.structure.junctions] + [plan.structure.intervals])
    legs = [(START, PICK), (PICK, PLACE), (PLACE, START)]

    def total(hold):
        return sum(reach(a, b, 1.0, int(n), start_hold=(i == 0) or hold, goal_hold=(i == 2) or hold).cost
                   for i, ((a, b), n) in enumerate(zip(legs, counts)))

    relaxed, held = total(False), total(True)
    assert relaxed * (1 + 1e-9) < plan.cost < held * (1 - 1e-3)


def test_a_free_segment_with_a_time_price_equals_its_independent_free_reach():
    problem = sequence(free=True)
    plan = armopt.solve(problem, starts=1)
    assert plan.converged, plan.message
    segment = plan.phases["segments"][1]
    place = segment["arrive_s"] - segment["start_s"]
    assert 0.5 < place < 2.0 and plan.duration == pytest.approx(2.0 + place + 0.6)
    counts = np.diff([0] + [j.node for j in plan.structure.junctions] + [plan.structure.intervals])
    # the nearest class's guess only (the cycle's local solve turns only the whole cycle; a swing
    # of this segment alone the other way is another, here cheaper, local optimum)
    single = reach(PICK, PLACE, {"free": True, "min": 0.5, "max": 2.0, "guess": 1.0}, int(counts[1]), True, True,
                   cost={"time": 20.0}, starts=1)
    assert single.duration == pytest.approx(place, rel=1e-5)
    assert segment["cost"] == pytest.approx(single.cost + holding_effort(PLACE, 0.3)[0] + 20.0 * 0.3, rel=1e-6)


def test_the_default_solve_swings_single_segments_and_each_matches_its_own_reach(cycle):
    """The local solve of a sequence also tries each segment swung one turn either
    way. It is never dearer than the nearest class alone, and the segment it turned
    is the independent reach in that turned class (the rests decouple them)."""
    problem, nearest = cycle
    plan = armopt.solve(problem)
    assert plan.converged and plan.cost <= nearest.cost * (1 + 1e-9)
    labels = [s.label for s in plan.starts]
    assert any("phase 2 turn -1" in label for label in labels) and any("phase 1 turn +1" in label for label in labels)
    counts = np.diff([0] + [j.node for j in plan.structure.junctions] + [plan.structure.intervals])
    legs = [(START, PICK, PICK), (PICK, PLACE, PLACE), (PLACE, START, None)]
    from armopt.searchspace import Guess, base_winding

    # here the place segment swung the other way is the cheaper cycle (measured 352 against 465)
    turn = plan.best_start
    assert "phase" in turn and plan.cost < nearest.cost, (turn, plan.cost, nearest.cost)
    chosen = int(turn.split("phase ")[1].split()[0]) - 1
    for i, (segment, (a, b, rest_at), n) in enumerate(zip(plan.phases["segments"], legs, counts)):
        # in the cycle's form (separated: armopt.localsolve.compressed); from one
        # guess the compressed form of the same NLP can end in another optimum
        data = {"arm": ARM, "start": {"xy": a, "hold": True}, "goal": {"xy": b, "hold": True}, "duration": 1.0,
                "transcription": {"intervals": int(n), "refine": False, "form": "separated"}}
        single_problem = parse_problem(data, source="<test>", default_name="leg")
        k = base_winding(single_problem)[0] + (int(turn.split("turn ")[1]) if i == chosen else 0)  # the leg's class
        single = armopt.solve(single_problem, guess=Guess("leg", 1.0, (k, k)))
        rest = holding_effort(rest_at, 0.3)[0] if rest_at else 0.0
        assert segment["cost"] == pytest.approx(single.cost + rest, rel=1e-6), (i, turn)


# ---------------------------------------------------------------------- plumbing
def test_a_plain_reach_builds_the_same_nlp_as_before():
    plain = via_problem([])
    structure = planner.structure_of(plain)
    assert structure.junctions == () and structure.phase_total == ""
    assert structure == planner.structure_of(plain.with_changes(via=()))
    layout = nlp.Parameters(structure.obstacles, structure.intervals)
    assert all(layout.slices[k].stop == layout.slices[k].start for k in ("junctions", "phase_total", "dwells"))


def test_phases_take_hermite_simpson_separated_unless_asked():
    """``form: auto``: the phases' starts were tuned on the separated form
    (armopt.localsolve.compressed); a plain reach's local solve is compressed."""
    via = [{"xy": [0.2, 1.2]}]
    assert not planner.structure_of(via_problem(via)).compressed
    assert planner.structure_of(via_problem([])).compressed == planner.structure_of(via_problem([])).jit
    asked = via_problem(via).with_changes(transcription=replace(via_problem(via).transcription, form="compressed"))
    assert planner.structure_of(asked).compressed


def test_phases_are_solved_locally_and_the_summary_reports_them(tmp_path):
    path = ROOT / "problems" / "via_point.yaml"
    run = subprocess.run([sys.executable, "-m", "armopt", "solve", str(path), "--out", str(tmp_path), "--global", "--no-figures"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    summary = json.loads((tmp_path / "via_point" / "summary.json").read_text())
    assert summary["search"]["mode"] == "local"
    (first, second) = summary["via"]
    assert first["time_s"] == pytest.approx(0.4) and first["miss_m"] < 1e-6 and second["miss_m"] < 1e-6
    assert 0.4 < second["time_s"] < summary["duration"] and second["velocity_miss_m_s"] < 1e-6


BAD = [
    ({"via": [{"xy": [2.5, 0.0]}]}, "<test>: via[0].xy: point (2.5, 0) is outside the reachable annulus"),
    ({"via": [{"xy": [1.0, 0.9], "time": 1.0}]}, "<test>: via[0].time: 1 s is not inside the duration (0, 1) s"),
    ({"via": [{"xy": [1.0, 0.9], "time": 0.6}, {"xy": [0.2, 1.6], "time": 0.4}]},
     "<test>: via[1].time: 0.4 s is not after via[0].time = 0.6 s"),
    ({"via": [{"xy": [1.0, 0.9], "time": 4.5}], "duration": {"free": True, "min": 0.5, "max": 4.0}},
     "<test>: via[0].time: 4.5 s is not inside the longest duration (duration.max) (0, 4) s"),
    ({"via": [{"xy": [1.0, 0.9], "speed": 1}]}, "<test>: via[0].speed: unknown key"),
    ({"via": {"xy": [1.0, 0.9]}}, "<test>: via: expected a list of points"),
    ({"via": [{"xy": [1.0, 0.9]}], "transcription": {"intervals": 3}}, "<test>: transcription.intervals: 3 intervals for 2 phases"),
    ({"goals": [{"xy": [0.8, 0.9], "duration": 1.0}]}, "<test>: goals: give goal (one reach) or goals (a sequence), not both"),
    ({"goal": None, "goals": [{"xy": [0.8, 0.9], "duration": 1.0}]}, "<test>: duration: with goals, each goal gives its own"),
    ({"goal": None, "duration": None, "goals": [{"xy": [0.8, 0.9]}, {"xy": [0.8, 0.9], "duration": 1}]},
     "<test>: goals[0].duration: missing required key"),
    ({"goal": None, "duration": None, "goals": [{"xy": [0.8, 0.9], "duration": 1}, {"xy": [3, 0], "duration": 1}]},
     "<test>: goals[1].xy: point (3, 0) is outside the reachable annulus"),
    ({"goal": None, "duration": None, "goals": [{"xy": [0.8, 0.9], "duration": {"free": True, "min": 2, "max": 1}}, {"xy": [1, 1], "duration": 1}]},
     "<test>: goals[0].duration.max: must be > goals[0].duration.min (2), got 1"),
    ({"goal": None, "duration": None, "goals": [{"xy": [0.8, 0.9], "duration": 1, "dwell": -1}, {"xy": [1, 1], "duration": 1}]},
     "<test>: goals[0].dwell: must be >= 0"),
    ({"goal": None, "duration": None, "goals": [{"xy": [0.8, 0.9], "duration": 1, "dwell": 0.2, "hold": False}, {"xy": [1, 1], "duration": 1}]},
     "<test>: goals[0].hold: a dwell rests with the holding torque on both sides"),
    ({"goal": None, "duration": None, "via": [{"xy": [1.0, 0.9]}], "goals": [{"xy": [0.8, 0.9], "duration": 1}, {"xy": [1, 1], "duration": 1}]},
     "<test>: via: via points go with goal, not with goals"),
    ({"via": [{"xy": [1.0, 0.9]}], "obstacles": [{"center": [1.0, 0.9], "radius": 0.1}]},
     "<test>: via[0].xy: the point (1, 0.9) lies inside obstacles[0]"),
]


@pytest.mark.parametrize("changes, message", BAD, ids=[m.split(": ")[1] for _, m in BAD])
def test_bad_via_points_and_goals_are_one_line_input_errors(changes, message):
    data = {"arm": ARM, "start": {"xy": START}, "goal": {"xy": GOAL}, "duration": 1.0}
    for key, value in changes.items():
        if value is None:
            data.pop(key)
        else:
            data[key] = value
    with pytest.raises(ProblemError) as caught:
        parse_problem(data, source="<test>")
    text = str(caught.value)
    assert text.startswith(message) and "\n" not in text, text


def test_armopt_check_names_the_key_and_exits_2(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("arm: {lengths: [1, 1], masses: [1, 1]}\nstart: {xy: [1.2, -0.6]}\ngoal: {xy: [-0.4, 1.3]}\n"
                    "via: [{xy: [1.0, 0.9], time: 0.7}, {xy: [0.2, 1.6], time: 0.3}]\nduration: 1.0\n")
    run = subprocess.run([sys.executable, "-m", "armopt", "check", str(path)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "via[1].time: 0.3 s is not after via[0].time = 0.7 s" in lines[0], run.stderr


def test_a_single_goal_with_a_rest_is_the_held_reach_and_the_rest():
    data = {"arm": ARM, "start": {"xy": START}, "goals": [{"xy": PICK, "duration": 1.0, "dwell": 0.5}],
            "transcription": {"intervals": 30, "refine": False}}
    plan = armopt.solve(parse_problem(data, source="<test>"))
    assert plan.converged, plan.message
    single = reach(START, PICK, 1.0, 30, start_hold=False, goal_hold=True)
    assert plan.duration == pytest.approx(1.5) and plan.t[-1] == pytest.approx(1.5)
    assert plan.cost == pytest.approx(single.cost + holding_effort(PICK, 0.5)[0], rel=1e-9)


def test_fatrop_asked_for_with_phases_is_an_input_error_not_a_silent_switch(tmp_path):
    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    run = subprocess.run([sys.executable, "-m", "armopt", "solve", str(root / "problems" / "via_point.yaml"), "--solver", "fatrop",
                          "--out", str(tmp_path), "--no-figures"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "solver fatrop" in lines[0] and "via_point.yaml" in lines[0], run.stderr
    assert not (tmp_path / "via_point" / "summary.json").exists()


def test_each_round_of_a_sequences_refinement_is_bounded_in_wall_time(monkeypatch):
    """Each round builds a new NLP, so each is capped at refine.REFINE_MAX_WALL_S, as a
    new interval count is for one phase (a round was bounded only by a solve's 120 s);
    the plan keeps the uncapped structure, its layout."""
    from armopt import localsolve, phases
    from armopt.problem import load_problem
    from armopt.refine import REFINE_MAX_WALL_S

    built = []
    real = localsolve.built_for

    def spy(structure, problem):
        built.append(structure)
        return real(structure, problem)

    monkeypatch.setattr(localsolve, "built_for", spy)
    problem = load_problem(ROOT / "problems" / "pick_and_place.yaml")
    plan = planner.solve(problem, workers=1)
    rounds = [s for s in built if s.intervals != problem.transcription.intervals]
    assert plan.success and len(plan.refinement["meshes"]) > 1 and rounds
    assert all(float(dict(s.options)["max_wall_time"]) <= REFINE_MAX_WALL_S for s in rounds)
    assert float(dict(plan.structure.options).get("max_wall_time", nlp.MAX_WALL_TIME_S)) > REFINE_MAX_WALL_S
    assert phases.active(problem)
