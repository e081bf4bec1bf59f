"""Accuracy you can trust: error-controlled meshes, audits with a verdict, tracking verdicts, holds.

The local error is checked here by an integration of its own: each interval on
its own, SciPy's DOP853 at tight tolerances, and the closed-form dynamics of
docs/model.md written out in test_dynamics.py, not the planner's.
"""

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest
import yaml
from scipy.integrate import solve_ivp

from armopt import nlp
from armopt.planner import solve
from armopt.problem import load_problem
from armopt.errors import ProblemError
from armopt.refine import refine
from armopt.tracking import track

from conftest import BASIC, PROBLEMS, ROOT, make_problem, merge
from test_dynamics import closed_form


def independent_local_errors(plan) -> np.ndarray:
    """Each interval's local error [rad] (audit.py's definition), from the nodes of
    trajectory.csv and the interval's own polynomials, one DOP853 run per interval."""
    arm = plan.problem.arm
    S = arm.actuation_matrix
    state, torque = plan.trajectory.state_poly, plan.trajectory.torque_poly
    errors = []
    for k in range(plan.intervals):
        t0, t1 = plan.t[k], plan.t[k + 1]
        h = t1 - t0

        def piece(coeffs, t):
            s = (t - t0) / h
            return sum(c * s**i for i, c in enumerate(coeffs))

        def rate(t, x):
            mass, bias, gravity = closed_form(arm, x[:2], x[2:])
            return np.concatenate([x[2:], np.linalg.solve(mass, S @ piece(torque.coeffs[k], t) - bias - gravity)])

        x0 = np.concatenate([plan.q[k], plan.qd[k]])
        times = np.linspace(t0, t1, 9)
        run = solve_ivp(rate, (t0, t1), x0, method="DOP853", rtol=1e-12, atol=1e-12, t_eval=times)
        assert run.success
        polynomial = np.array([piece(state.coeffs[k], t) for t in times]).T
        error = np.abs(run.y - polynomial)
        errors.append(max(error[:2].max(), h * error[2:].max()))
    return np.array(errors)


def with_transcription(problem, **changes):
    return problem.with_changes(transcription=dataclasses.replace(problem.transcription, **changes))


def write(tmp_path, data, name="p.yaml"):
    """The problem as a file; named by the file (its results go to DIR/p/)."""
    path = tmp_path / name
    path.write_text(yaml.safe_dump({k: v for k, v in data.items() if k != "name"}))
    return path


def armopt_cli(*args):
    return subprocess.run([sys.executable, "-m", "armopt", *map(str, args)], capture_output=True, text=True, timeout=600)


# ---------------------------------------------------------------------- the tolerance is met
@pytest.mark.parametrize("path", PROBLEMS, ids=lambda p: p.stem)
def test_every_bundled_problem_meets_its_tolerance_by_an_independent_integration(path):
    # The local search's optimum: the default (global) solve of each file is
    # test_planner's, where success now needs the audit's verdict too; here
    # the audit's estimate itself is checked, on every file, independently.
    problem = load_problem(path)
    plan = solve(problem, mode="local")
    assert plan.success and plan.status in ("optimal", "acceptable"), (plan.status, plan.warnings)
    assert plan.warnings == []
    errors = independent_local_errors(plan)
    assert errors.max() <= problem.transcription.tolerance, errors.max()
    # The audit's own estimate (all intervals in one run, the planner's dynamics) agrees.
    np.testing.assert_allclose(plan.audit.local_errors, errors, rtol=1e-3, atol=1e-9)


def test_an_under_resolved_plan_is_refined_until_it_meets_the_tolerance():
    coarse = solve(make_problem(transcription={"intervals": 6, "refine": False}))
    assert coarse.converged and coarse.status == "inaccurate" and not coarse.success
    assert coarse.audit.local_error > 100 * coarse.audit.tolerance
    plan = refine(coarse.problem, coarse)
    assert plan.success and plan.status == "optimal"
    assert independent_local_errors(plan).max() <= 1e-5
    mesh = plan.mesh
    assert mesh.sum() == pytest.approx(1.0) and mesh.max() > 1.3 * mesh.min()  # fitted to the error, not uniform
    assert len(plan.t) == plan.intervals + 1 and np.all(np.diff(plan.t) > 0)
    assert [m["intervals"] for m in plan.refinement["meshes"]][0] == 6


def test_a_refinement_with_an_iteration_cap_keeps_each_re_solve_to_it_and_the_plans_structure():
    """The cap the planner gives a rival's refinement (planner.RIVAL_MAX_ITER):
    each re-solve stops at it, and a plan refined under it keeps its structure
    (options included), so that it warm-starts a neighbour as any plan does."""
    coarse = solve(make_problem(transcription={"intervals": 6, "refine": False}))
    free = refine(coarse.problem, coarse)
    assert free.success and max(m["intervals"] for m in free.refinement["meshes"]) > 6
    iterations = free.iterations - coarse.iterations  # the re-solves'
    assert iterations > 2 * (len(free.refinement["meshes"]) - 1)  # more than 2 a re-solve on average
    capped = refine(coarse.problem, coarse, max_iter=2)
    history = capped.refinement["meshes"]
    # the first re-solve stops at 2 iterations, unconverged: the last converged plan stays, inaccurate
    assert len(history) == 2 and history[1]["status"] == "max-iterations"
    assert capped is not free and capped.status == "inaccurate" and capped.intervals == 6
    assert "did not converge" in capped.warnings[-1]
    # Refined under a cap that does not bind, the plan is the uncapped one's, structure and all.
    loose = refine(coarse.problem, coarse, max_iter=500)
    assert loose.cost == free.cost and loose.intervals == free.intervals
    assert loose.structure == free.structure and dict(loose.structure.options).get("max_iter") is None


@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
def test_every_re_solve_of_a_refinement_is_bounded_in_wall_time(solver, monkeypatch):
    """refine.REFINE_MAX_WALL_S bounds each re-solve (IPOPT keeps to it, fatrop is
    stopped at it): with a bound no solve can meet, the first re-solve ends at it
    and the plan stays the last converged one, inaccurate, saying why."""
    from armopt import refine as refinement

    coarse = solve(make_problem(transcription={"intervals": 6, "refine": False, "solver": solver}))
    assert coarse.converged and coarse.solver == solver and not coarse.audit.accurate
    monkeypatch.setattr(refinement, "REFINE_MAX_WALL_S", 1e-6)
    stopped = refine(coarse.problem, coarse)
    history = stopped.refinement["meshes"]
    assert len(history) == 2 and history[1]["status"] == "time-limit"
    assert stopped.intervals == 6 and stopped.status == "inaccurate"
    assert "did not converge (time-limit)" in stopped.warnings[-1]
    assert stopped.structure == coarse.structure  # the plan keeps its own structure, not the bound's


def test_a_re_solve_that_moves_the_points_on_the_plans_own_count_builds_nothing():
    from armopt.refine import next_mesh, resolve

    coarse = solve(make_problem(transcription={"intervals": 12, "refine": False}))
    mesh = next_mesh(coarse.mesh, coarse.audit.local_errors, coarse.problem.transcription.tolerance, 4, 12, 12)
    assert len(mesh) == 12 and not np.allclose(mesh, coarse.mesh)  # the points moved, the count kept
    before = nlp.build.cache_info()
    moved = resolve(coarse.problem, coarse, mesh)  # as the refinement calls it on the plan's own count
    assert nlp.build.cache_info().misses == before.misses and moved.converged


def test_a_fatrop_re_solve_stopped_by_the_cap_does_not_go_on_to_ipopt():
    from armopt.refine import next_mesh, resolve

    coarse = solve(make_problem(transcription={"intervals": 6, "refine": False, "solver": "fatrop"}))
    assert coarse.converged and coarse.solver == "fatrop"
    mesh = next_mesh(coarse.mesh, coarse.audit.local_errors, coarse.problem.transcription.tolerance, 4, 400)
    stopped = resolve(coarse.problem, coarse, mesh, max_iter=1)
    assert not stopped.converged and stopped.solver == "fatrop"  # fatrop, stopped at the cap: no IPOPT after it
    assert stopped.structure.solver == "fatrop" and "max_iter" not in dict(stopped.structure.options)
    free = resolve(coarse.problem, coarse, mesh)
    assert free.converged and free.cost < coarse.cost + 1.0


@pytest.fixture(scope="module")
def converged_cost():
    """The basic reach's cost from a fine Radau mesh (error ~1e-10 relative)."""
    plan = solve(make_problem(transcription={"method": "radau", "intervals": 120, "degree": 4, "refine": False}))
    assert plan.success
    return plan.cost


@pytest.mark.parametrize("method, order", [("hermite-simpson", 4), ("trapezoidal", 2)])
def test_the_cost_on_a_refined_mesh_converges_at_the_schemes_order(method, order, converged_cost):
    # Grid convergence on the refined, non-uniform mesh: split every interval in 2, then 4.
    plan = solve(make_problem(transcription={"method": method, "intervals": 8, "tolerance": 1e-4}))
    assert plan.success and plan.audit.local_error <= 1e-4
    errors = []
    for split in (1, 2, 4):
        mesh = np.repeat(plan.mesh / split, split)
        finer = solve(with_transcription(plan.problem, intervals=len(mesh), mesh=tuple(mesh), refine=False))
        assert finer.converged
        errors.append(abs(finer.cost - converged_cost))
    observed = [math.log2(errors[i] / errors[i + 1]) for i in range(2)]
    assert all(abs(o - order) < 0.6 for o in observed), (errors, observed)


def test_a_long_swing_needs_fewer_than_twice_the_intervals_of_a_uniform_mesh():
    problem = with_transcription(load_problem(ROOT / "problems" / "free_duration.yaml"), intervals=20)
    plan = solve(problem, mode="local")
    assert plan.success and plan.audit.local_error <= 1e-5
    assert plan.refinement["meshes"][0]["intervals"] == 20
    assert independent_local_errors(plan).max() <= 1e-5
    # A uniform mesh of half as many intervals misses the tolerance: it needs more than half.
    half = solve(with_transcription(problem, intervals=plan.intervals // 2, refine=False), mode="local")
    assert half.converged and half.audit.local_error > 1e-5


def test_moving_the_points_needs_no_rebuild(basic):
    first = solve(with_transcription(basic, intervals=12, refine=False))
    before = nlp.build.cache_info()
    mesh = np.linspace(1.0, 2.0, 12)
    moved = solve(with_transcription(basic, intervals=12, mesh=tuple(mesh / mesh.sum()), refine=False))
    after = nlp.build.cache_info()
    assert after.misses == before.misses and moved.build_time_s == 0.0
    np.testing.assert_allclose(np.diff(moved.t), moved.duration * mesh / mesh.sum(), rtol=1e-12)
    assert moved.cost != pytest.approx(first.cost, rel=1e-9)  # a different mesh, a different discretisation


@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
def test_both_solvers_agree_on_a_non_uniform_mesh(solver, basic):
    mesh = np.linspace(2.0, 1.0, 10)
    problem = with_transcription(basic, intervals=10, mesh=tuple(mesh / mesh.sum()), refine=False)
    reference = solve(problem, solver="ipopt", expand=True)
    plan = solve(problem, solver=solver)
    assert plan.cost == pytest.approx(reference.cost, rel=1e-8)


# ---------------------------------------------------------------------- the verdict
def test_a_tolerance_out_of_reach_within_the_cap_is_inaccurate_and_exits_1(tmp_path):
    data = merge(BASIC, {"transcription": {"intervals": 10, "tolerance": 1e-9, "max_intervals": 20}})
    result = armopt_cli("solve", write(tmp_path, data), "--out", tmp_path, "--no-figures")
    assert result.returncode == 1, result.stderr
    summary = json.loads((tmp_path / "p" / "summary.json").read_text())
    assert summary["status"] == "inaccurate" and summary["success"] is False and summary["verdict"] == "inaccurate"
    assert summary["solver_status"] == "optimal"
    assert summary["intervals"] <= 20 and summary["local_error"] > 1e-9
    assert any("exceeds the tolerance" in w for w in summary["warnings"])
    rows = (tmp_path / "p" / "trajectory.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + summary["intervals"] + 1  # a header, one row per node
    assert "inaccurate" in result.stdout


ELBOW_CUT = {"limits": {"elbow": [0.1, 2.0], "velocity": [6.0, 5.0]}}


def test_an_elbow_cut_between_the_collocation_points_is_a_violation():
    plan = solve(make_problem(**ELBOW_CUT, transcription={"intervals": 8, "refine": False}))
    assert plan.converged and plan.status == "violates-limits" and not plan.success
    # Independently: sampled densely, the elbow angle passes its upper limit between the nodes ...
    q = plan.trajectory.state(np.linspace(0, plan.duration, 4001))[:, :2]
    cut = (q[:, 1] - q[:, 0]).max() - 2.0
    assert cut > 1e-4
    assert plan.audit.violations["elbow"] == pytest.approx(cut, rel=0.05)
    assert any(w.startswith("elbow limit violated between the nodes") for w in plan.warnings)
    # ... but not at the nodes, where the NLP bounds it.
    assert (plan.q[:, 1] - plan.q[:, 0]).max() <= 2.0 + 1e-8
    # The report line names the limit over its threshold, not "held".
    from armopt.report import describe_plan

    line = next(l for l in describe_plan(plan).splitlines() if "worst excess over a limit" in l)
    assert f"over the threshold: elbow (threshold {plan.audit.thresholds['elbow']:.3g} rad)" in line and "held" not in line


def test_an_excess_within_its_threshold_is_reported_as_held():
    """The dense check finds a velocity limit's round-off excess (below the
    solver's tolerance, 1e-6 of the limit): reported, and said to hold."""
    plan = solve(make_problem(limits={"velocity": [6.0, 5.0]}))
    assert plan.success and plan.audit.violations["velocity"] <= plan.audit.thresholds["velocity"]
    from armopt.report import describe_plan

    line = next(l for l in describe_plan(plan).splitlines() if "worst excess over a limit" in l)
    assert line.endswith("(each within its threshold: held)") and "velocity" in line


def test_refinement_keeps_the_elbow_within_its_limit_between_the_points():
    plan = solve(make_problem(**ELBOW_CUT, transcription={"intervals": 8}))
    assert plan.success, plan.warnings
    q = plan.trajectory.state(np.linspace(0, plan.duration, 4001))[:, :2]
    assert (q[:, 1] - q[:, 0]).max() <= 2.0 + 1e-5


def test_violations_are_zero_when_the_limits_hold_and_carry_units(basic):
    plan = solve(make_problem(limits={"torque": [40, 40], "elbow": [-1.0, 3.5]}))
    assert plan.success and plan.audit.violations == {"torque": 0.0, "elbow": 0.0}  # slack is not a violation


# ---------------------------------------------------------------------- tracking verdict
def test_a_diverging_tracking_loop_fails_and_exits_1(tmp_path):
    # A control period of 20 ms is too slow for this spring: the loop runs away.
    data = merge(BASIC, {"tracking": {"rate_hz": 50, "controllers": [
        {"kind": "virtual-spring", "stiffness": 400, "damping": 40, "feedforward": True, "gravity_compensation": True},
    ]}})
    result = armopt_cli("track", write(tmp_path, data), "--out", tmp_path, "--no-figures")
    assert result.returncode == 1, result.stderr
    [entry] = json.loads((tmp_path / "p" / "tracking.json").read_text())
    assert entry["status"] == "failed" and entry["failure"] == "the closed loop diverged"
    assert "FAILED" in result.stdout and "likely unstable" in result.stderr


def test_a_tracking_error_over_its_threshold_fails_and_a_good_one_passes(basic):
    spring = {"kind": "virtual-spring", "stiffness": 400, "damping": 40, "gravity_compensation": True}
    plan = solve(make_problem(tracking={"max_rms_m": 0.002, "controllers": [
        dict(spring, feedforward=True), dict(spring, feedforward=False),
    ]}))
    spring, plain = track(plan)
    assert spring.passed and spring.rms_error_m < 0.002 and spring.warnings == []
    assert not plain.passed and plain.rms_error_m > 0.002 and "tracking.max_rms_m" in plain.failure


def test_batch_track_exits_1_when_a_controller_fails(tmp_path):
    data = merge(BASIC, {"tracking": {"max_rms_m": 1e-6}})
    result = armopt_cli("batch", write(tmp_path, data), "--out", tmp_path / "out", "--track", "--no-progress", "-j", "1")
    assert result.returncode == 1, result.stdout + result.stderr
    assert "a tracked controller failed" in result.stderr
    assert json.loads((tmp_path / "out" / "p" / "tracking.json").read_text())[0]["status"] == "failed"


# ---------------------------------------------------------------------- holds
@pytest.mark.parametrize(
    "transcription",
    [
        {"method": "hermite-simpson", "dynamics": "implicit"},
        {"method": "hermite-simpson", "dynamics": "explicit"},
        {"method": "trapezoidal", "dynamics": "implicit"},
        {"method": "radau", "dynamics": "implicit"},
        {"method": "radau", "dynamics": "explicit"},
    ],
    ids=lambda t: "-".join(t.values()),
)
def test_a_hold_ends_at_the_holding_torque_with_zero_acceleration(transcription):
    start_hold = transcription["method"] != "radau"  # radau has no torque at the start
    problem = make_problem(
        start={"hold": start_hold}, goal={"hold": True}, transcription=dict(transcription, intervals=20)
    )
    plan = solve(problem)
    assert plan.success, plan.warnings
    arm = problem.arm
    np.testing.assert_allclose(plan.tau[-1], arm.gravity_torques(problem.goal.q), atol=1e-6)
    np.testing.assert_allclose(arm.forward_dynamics(plan.q[-1], plan.qd[-1], plan.tau[-1]), 0.0, atol=1e-6)
    np.testing.assert_allclose(plan.trajectory.state_rate([plan.duration])[0, 2:], 0.0, atol=1e-6)
    if start_hold:
        np.testing.assert_allclose(plan.tau[0], arm.gravity_torques(problem.start.q), atol=1e-6)
    # Without the hold the plan ends with a step to the holding torque (1.6 -> 7.4 N m on the basic reach).
    free = solve(make_problem(transcription=dict(transcription, intervals=20)))
    assert np.abs(free.tau[-1] - arm.gravity_torques(problem.goal.q)).max() > 1.0
    assert plan.cost > free.cost


# ---------------------------------------------------------------------- the keys
@pytest.mark.parametrize(
    "changes, message",
    [
        ({"transcription": {"tolerance": -1e-5}}, "transcription.tolerance: must be > 0"),
        ({"transcription": {"tolerance": "tight"}}, "transcription.tolerance: expected a number"),
        ({"transcription": {"intervals": 50, "max_intervals": 20}}, "transcription.max_intervals: must be >= transcription.intervals"),
        ({"transcription": {"refine": "yes"}}, "transcription.refine: expected true or false"),
        ({"goal": {"hold": 1}}, "goal.hold: expected true or false"),
        ({"goal": {"hold": True, "velocity": [1.0, 0.0]}}, "goal.hold: a hold ends at rest"),
        ({"start": {"hold": True}, "transcription": {"method": "radau"}}, "start.hold: radau has no torque variable"),
        ({"tracking": {"max_rms_m": 0}}, "tracking.max_rms_m: must be > 0"),
    ],
)
def test_bad_accuracy_keys_name_the_key(changes, message):
    with pytest.raises(ProblemError, match=message.replace(".", r"\.")):
        make_problem(**changes)


def test_a_bad_key_is_one_line_and_exit_2(tmp_path):
    result = armopt_cli("solve", write(tmp_path, merge(BASIC, {"transcription": {"tolerance": 0}})), "--out", tmp_path)
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "transcription.tolerance" in result.stderr


def test_refinement_grows_the_mesh_when_moving_its_points_does_not_suffice():
    """velocity_free_window's best optimum misses the tolerance by 1.5x on a
    few of 93 intervals: moving the points alone went round six times and gave
    up inaccurate. After a moved-only round the count must grow."""
    plan = solve(load_problem(ROOT / "bench" / "global" / "velocity_free_window.yaml"))
    assert plan.success and plan.audit.accurate, plan.warnings
    meshes = plan.refinement["meshes"]
    for a, b, c in zip(meshes, meshes[1:], meshes[2:]):
        # never two moved-only rounds in a row on an inaccurate plan
        assert not (a["intervals"] == b["intervals"] == c["intervals"] and b["status"] == "inaccurate"), meshes
