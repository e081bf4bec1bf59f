"""What the speed work must not break: the build cache's bookkeeping, the careful
reference agreeing with armopt, one sampling call for the whole initial vector.
(Timings are measured by `armopt bench`, never asserted.)"""

import dataclasses
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from armopt import bench, nlp
from armopt.planner import solve, structure_of
from armopt.searchspace import Guess

from conftest import make_problem


def test_a_fresh_build_reports_its_time_when_the_cache_is_full():
    # The cache held 64 structures; a build past that used to report 0 s.
    nlp.build.cache_clear()
    base = structure_of(make_problem(transcription={"method": "trapezoidal", "intervals": 2}), "ipopt")
    for n in range(2, 2 + nlp.build.cache_info().maxsize):
        nlp.build(dataclasses.replace(base, intervals=n))
    assert nlp.build.cache_info().currsize == nlp.build.cache_info().maxsize
    plan = solve(make_problem(transcription={"method": "trapezoidal", "intervals": 90}))
    assert plan.build_time_s > 0
    again = solve(make_problem(transcription={"method": "trapezoidal", "intervals": 90}))
    assert again.build_time_s == 0


def test_the_careful_script_reaches_armopts_optimum():
    namespace = bench._careful_namespace()
    solver, start, _ = namespace["build"](50, 1.0)
    _, cost, iterations = namespace["solve"](solver, start)
    plan = solve(bench.problem())
    assert plan.cost == pytest.approx(cost, rel=1e-8)
    assert plan.iterations <= iterations + 1


def test_the_careful_script_over_a_sweeps_goals_solves_armopts_problems():
    """The batch bench's reference (the careful script over the sweep's own
    reaches, from armopt's end states) reaches armopt's optimum on each."""
    import yaml

    spec = {"sweep": {"base": dict(bench.BASIC, transcription={"method": "hermite-simpson", "intervals": 50, "refine": False}), "name": "goals",
                      "grid": {"goal.xy[0]": [-1.0, 0.6], "goal.xy[1]": [-0.8, 1.2]}}}
    from armopt.sweep import iter_points, parse_sweep

    problems = [p.problem for p in iter_points(parse_sweep("goals.yaml", spec))]
    ends = bench._sweep_ends(Path("goals.yaml"), spec)
    runs = bench._careful_namespace()["reaches"](ends)
    assert len(runs) == len(problems) == 4
    for problem, (_, cost, _, success) in zip(problems, runs):
        assert success
        assert solve(problem, mode="local", starts=1).cost == pytest.approx(cost, rel=1e-8)
    summary = bench.careful_goals(ends)
    assert summary["count"] == 4 and summary["converged"] == 4 and summary["mean_s"] > 0


def test_the_batch_bench_sets_each_row_against_the_careful_runs_around_it(monkeypatch):
    """The machine's speed drifts within a run: the careful script's reference is
    measured before each batch and after the last (after a discarded warm-up),
    and each row is set against the two measurements around it."""
    import armopt.batch

    calls = []

    def careful(ends):
        calls.append("careful")
        return {"count": len(ends), "mean_s": 0.001 * len(calls), "median_s": 0.001, "iterations": 7.0, "converged": len(ends)}

    def batch(paths, out, jobs, **kwargs):
        calls.append(f"batch {jobs}")
        rows = [{"solve_time_s": 0.005}] * 4
        return SimpleNamespace(counts={"solved": 4, "failed": 0}, rows=rows, wall_time_s=0.1)

    monkeypatch.setattr(bench, "careful_goals", careful)
    monkeypatch.setattr(armopt.batch, "run_batch", batch)
    monkeypatch.setattr(bench, "careful_script", lambda intervals, repeats: (None, [0.004], None, None))
    rows, bare, goals = bench.batch_throughput(goals_per_axis=2)
    batches = [c for c in calls if c.startswith("batch")]
    assert calls == ["careful"] + [c for b in batches for c in ("careful", b)] + ["careful"]
    assert len(goals) == len(rows) + 1 and len(rows) == len(batches) >= 2 and bare == 0.004
    for row, before, after in zip(rows, goals[:-1], goals[1:]):
        assert row["careful_s"] == pytest.approx((before["mean_s"] + after["mean_s"]) / 2, rel=1e-12)
    # the calls' positions (the warm-up first, then one before each batch and after the last): the warm-up is not one of them
    assert [g["mean_s"] for g in goals] == pytest.approx([0.002 * k for k in range(1, len(rows) + 2)])


def test_the_initial_vector_samples_every_block_in_one_call():
    problem = make_problem(transcription={"method": "radau", "intervals": 7, "degree": 3, "dynamics": "implicit"})
    built = nlp.build(structure_of(problem, "ipopt"))
    guess = Guess("g", 1.0, (0, 0), (0.3, -0.2))
    calls = []
    reference = built.guess_vector(problem, guess)

    def sample(t):
        calls.append(len(t))
        # A motion known in closed form: the state at each time is the time itself.
        t = np.asarray(t)
        return np.repeat(t[:, None], 4, axis=1), np.repeat(2 * t[:, None], 2, axis=1), np.repeat(3 * t[:, None], 2, axis=1)

    x0 = built.initial_vector(sample, 1.0)
    assert len(calls) == 1
    # Each block holds its own time: the state block of stage k starts at k h.
    state = x0[built.index["x"]]
    np.testing.assert_allclose(state[:, 0], np.arange(7) / 7)
    assert np.all(np.isfinite(reference)) and reference.shape == x0.shape


def test_every_solve_stops_at_its_wall_time_limit():
    plan = solve(make_problem(), solver="ipopt", solver_options={"max_wall_time": 1e-4})
    assert plan.status == "time-limit" and not plan.success
    assert "WallTime" in plan.message
    assert nlp.MAX_WALL_TIME_S > 0


def test_a_spinning_fatrop_solve_is_stopped_and_ipopt_takes_over():
    # A goal given in degrees made fatrop spin past its iteration limit for good.
    # In a subprocess with a timeout of its own, so a regression fails, not hangs.
    import subprocess
    import sys

    code = (
        "import dataclasses, armopt\n"
        "from armopt import nlp\n"
        "from armopt.bench import problem\n"
        "nlp.MAX_WALL_TIME_S = 3.0\n"
        "p = problem()\n"
        "p = p.with_changes(goal=dataclasses.replace(p.goal, q=(90.0, 45.0), xy=None, elbow=None))\n"
        "plan = armopt.solve(p, solver='fatrop', mode='local')\n"
        "print(plan.solver, '|', plan.fallback)\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    solver, fallback = run.stdout.strip().split(" | ")
    assert solver == "ipopt" and "wall-time limit" in fallback


@pytest.mark.parametrize("transcription", [{"method": "hermite-simpson", "intervals": 12}, {"method": "radau", "intervals": 8, "degree": 3}])
def test_the_compiled_local_error_agrees_with_dop853(transcription):
    from armopt import audit

    transcription = dict(transcription, refine=False)
    plan = solve(make_problem(transcription=transcription, duration=1.4), mode="local")
    fast = audit.local_errors(plan.problem.arm, plan.trajectory)
    reference = audit.local_errors_dop853(plan.problem.arm, plan.trajectory)
    assert fast[0].max() > 1e-7  # a coarse mesh: errors well above the integrators' own
    # The estimate to 1e-5 of itself (measured: 2e-6 at these long intervals,
    # 9e-11 absolute on the bundled problems' meshes).
    np.testing.assert_allclose(fast[0], reference[0], rtol=1e-5, atol=1e-10)
    np.testing.assert_allclose(fast[1], reference[1], rtol=1e-5, atol=1e-10)


@pytest.mark.parametrize("transcription", [{"method": "hermite-simpson", "intervals": 12}, {"method": "trapezoidal", "intervals": 9},
                                           {"method": "radau", "intervals": 8, "degree": 3}])
def test_the_defect_in_one_call_is_the_defect_sample_by_sample(transcription):
    """``max_defect`` (one mapped call over the intervals) against the definition:
    ``|x'(t) - f(x(t), S tau(t))|`` at every sampled time, by the model's ODE."""
    from armopt import audit, dynamics

    problem = make_problem(transcription=dict(transcription, refine=False), duration=1.4, arm={"actuation": "relative"})
    plan = solve(problem, mode="local")
    t = plan.trajectory.sample(10)
    x, xdot, tau = plan.trajectory.state(t), plan.trajectory.state_rate(t), plan.trajectory.torque(t)
    f = np.asarray(dynamics.ode(x.T, (tau @ problem.arm.actuation_matrix.T).T, problem.arm.parameters)).T
    reference = float(np.abs(xdot - f).max())
    assert reference > 1e-6  # a coarse mesh: a defect to find
    for compile in (False, True):
        assert audit._max_defect(problem.arm, plan.trajectory, 10, compile) == pytest.approx(reference, rel=1e-10)
    assert plan.audit.max_defect == pytest.approx(reference, rel=1e-10)


@pytest.mark.parametrize("transcription", [{"method": "hermite-simpson", "intervals": 12}, {"method": "trapezoidal", "intervals": 9},
                                           {"method": "radau", "intervals": 8, "degree": 3}])
def test_the_local_errors_in_one_call_are_the_comparison_point_by_point(transcription):
    """The local errors (integration and comparison in one mapped call) against
    the definition: each interval's RK4 states from its own start, compared
    with the state polynomial evaluated by numpy at each compared time."""
    from armopt import audit

    problem = make_problem(transcription=dict(transcription, refine=False), duration=1.4, arm={"actuation": "relative"})
    plan = solve(problem, mode="local")
    state, torque = plan.trajectory.state_poly, plan.trajectory.torque_poly
    h = np.diff(state.breaks)
    samples = 8
    integrate = audit._interval_integrator(problem.arm.actuation, torque.coeffs.shape[1] - 1, samples, audit.RK4_STEPS)
    angle, rate = [], []
    for k in range(len(h)):
        x = np.asarray(integrate(state.coeffs[k, 0], torque.coeffs[k].ravel(), h[k], problem.arm.parameters))
        t = state.breaks[k] + h[k] * np.linspace(0.0, 1.0, samples + 1)
        t[-1] = state.breaks[k + 1]
        polynomial = np.array([np.polyval(state.coeffs[k, ::-1, i], (t - state.breaks[k]) / h[k]) for i in range(4)])
        error = np.abs(x - polynomial)
        angle.append(error[:2].max())
        rate.append(error[2:].max())
    assert max(angle) > 1e-7  # a coarse mesh: errors to find
    for compile in (False, True):
        fast = audit.local_errors(problem.arm, plan.trajectory, samples, compile=compile)
        np.testing.assert_allclose(fast[0], angle, rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(fast[1], rate, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(plan.audit.local_errors, np.maximum(angle, np.array(rate) * h), rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("transcription", [{"method": "hermite-simpson", "intervals": 12}, {"method": "radau", "intervals": 8, "degree": 3}])
def test_the_plans_nodes_and_replay_are_the_polynomials_own_values(transcription):
    """The nodes read off the coefficients, and the replay's torques sampled in
    one call, are the values of the polynomials called at those times."""
    from armopt import integrate

    plan = solve(make_problem(transcription=dict(transcription, refine=False)), mode="local")
    breaks = plan.trajectory.state_poly.breaks
    assert np.array_equal(np.hstack([plan.q, plan.qd]), plan.trajectory.state(breaks))
    assert np.array_equal(plan.tau, plan.trajectory.torque(breaks))
    times = np.linspace(0.0, plan.duration, 41)
    calls = []

    def torque(t):
        calls.append(np.array(t))
        return plan.trajectory.torque(t)

    states = integrate.integrate_torques(plan.problem.arm, plan.q[0].tolist() + plan.qd[0].tolist(), times, torque)
    assert len(calls) == 1 and np.allclose(calls[0][::2], times) and np.allclose(calls[0][1::2], (times[:-1] + times[1:]) / 2)
    # against a step-by-step RK4 with the torques at each step's start, middle and end
    f = lambda x, tau: np.asarray(integrate.dynamics.ode(x, plan.problem.arm.actuation_matrix @ tau, plan.problem.arm.parameters)).ravel()
    x = states[0].copy()
    for a, b in zip(times[:-1], times[1:]):
        dt, tau = b - a, plan.trajectory.torque([a, (a + b) / 2, b])
        k1 = f(x, tau[0]); k2 = f(x + dt / 2 * k1, tau[1]); k3 = f(x + dt / 2 * k2, tau[1]); k4 = f(x + dt * k3, tau[2])
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(states[-1], x, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("where", ["torque", "state"])
def test_a_non_finite_trajectory_has_infinite_local_errors(where):
    """The kernel's maxima pass over a NaN (``fmax``): its checksum output must not."""
    from armopt import audit
    from armopt.trajectory import PiecewisePolynomial, Trajectory

    plan = solve(make_problem(transcription={"method": "hermite-simpson", "intervals": 6, "refine": False}), mode="local")
    state, torque = plan.trajectory.state_poly.coeffs.copy(), plan.trajectory.torque_poly.coeffs.copy()
    if where == "torque":
        torque[2, 1, 0] = np.nan
    else:
        state[2, 2, 0] = np.nan  # a higher coefficient: not the start state the integration begins from
    breaks = plan.trajectory.state_poly.breaks
    broken = Trajectory(PiecewisePolynomial(breaks, state), PiecewisePolynomial(breaks, torque))
    for compile in (False, True):
        angle, rate = audit.local_errors(plan.problem.arm, broken, compile=compile)
        assert np.all(np.isinf(angle)) and np.all(np.isinf(rate))
    assert np.all(np.isfinite(audit.local_errors(plan.problem.arm, plan.trajectory)[0]))
