"""Closed-loop tracking as control: accuracy, rate, feedforward, stiffness, stability, physics."""

import numpy as np
import pytest

import armopt
from armopt import controllers as ctl
from armopt.simulate import simulate
from armopt.tracking import reference, track

from conftest import make_problem

SPRING = ctl.VirtualSpring(stiffness=(400.0, 400.0), damping=(40.0, 40.0), feedforward=True, gravity_compensation=True)


@pytest.fixture(scope="module")
def plan():
    p = armopt.solve(make_problem())
    assert p.success
    return p


def rms(plan, controller, **kw):
    return track(plan, [controller], **kw)[0]


def test_exact_model_with_feedforward_tracks_below_a_millimetre(plan):
    spring = rms(plan, SPRING)
    computed = rms(plan, ctl.ComputedTorque())
    assert spring.rms_error_m < 1e-3 and computed.rms_error_m < 1e-3
    assert not spring.warnings and not computed.warnings


def test_error_shrinks_as_the_rate_rises(plan):
    errors = [rms(plan, SPRING, rate_hz=r).rms_error_m for r in (250, 1000, 4000)]
    assert errors[0] > errors[1] > errors[2]


def test_without_feedforward_the_error_is_larger(plan):
    plain = ctl.VirtualSpring(feedforward=False)
    assert rms(plan, plain).rms_error_m > 10 * rms(plan, SPRING).rms_error_m


def test_stiffer_springs_track_better_within_the_stable_range(plan):
    errors = [rms(plan, ctl.VirtualSpring(stiffness=(k, k), damping=(2 * k**0.5, 2 * k**0.5), feedforward=False)).rms_error_m for k in (100, 400, 1600, 6400)]
    assert all(a > b for a, b in zip(errors, errors[1:])), errors


def test_mass_mismatch_makes_the_error_grow(plan):
    exact = rms(plan, SPRING).rms_error_m
    heavier = plan.problem.arm.replace(masses=(1.3, 1.3))
    assert rms(plan, SPRING, plant=heavier).rms_error_m > 5 * exact


def test_a_stiffness_past_the_rate_limit_warns_and_really_is_unstable(plan):
    too_stiff = ctl.VirtualSpring(stiffness=(2e5, 2e5), damping=(40.0, 40.0), feedforward=True)
    warnings = ctl.stability_limit(too_stiff, plan.problem.arm, plan.q, 1e-3)
    assert warnings and "stiffness" in warnings[0]
    result = rms(plan, too_stiff)
    assert result.warnings and result.max_error_m > 0.1
    # ... while the default gains are well inside the limit.
    assert ctl.stability_limit(SPRING, plan.problem.arm, plan.q, 1e-3) == []


def test_the_seed_notes_spring_sign_pushes_the_arm_away(plan):
    # F = k (x - x0) is a negative stiffness: the loop runs away from the plan.
    wrong = ctl.VirtualSpring(stiffness=(-400.0, -400.0), damping=(40.0, 40.0), feedforward=False)
    right = ctl.VirtualSpring(stiffness=(400.0, 400.0), damping=(40.0, 40.0), feedforward=False)
    assert rms(plan, wrong).max_error_m > 5 * rms(plan, right).max_error_m


def test_after_a_disturbance_pulse_the_error_decays(plan):
    pushed = armopt.solve(
        make_problem(tracking={"disturbance": {"force": [8.0, 0.0], "start": 0.4, "duration": 0.05}, "settle": 1.0})
    )
    result = track(pushed, [SPRING])[0]
    undisturbed = rms(plan, SPRING)
    assert result.max_error_m > 5 * undisturbed.max_error_m
    error = np.hypot(*(result.actual_xy - result.desired_xy).T)
    t = result.run.t[1:]
    peak = error[(t > 0.4) & (t < 0.7)].max()
    assert error[t > 1.6].max() < peak / 20
    assert result.settle_time_s is not None


def _hold(problem, ticks):
    arm = problem.arm
    q = np.array(problem.start.q)
    xy = arm.fk(q)
    row = np.concatenate([q, [0, 0, 0, 0], arm.gravity_torques(q), xy, [0, 0]])
    return np.tile(row, (ticks, 1))


def test_gravity_compensation_alone_holds_the_arm_at_rest():
    problem = make_problem(arm={"masses": [2.0, 0.7]})
    holder = ctl.VirtualSpring(stiffness=(0.0, 0.0), damping=(0.0, 0.0), feedforward=False, gravity_compensation=True)
    run = simulate(holder, problem.arm, problem.arm, problem.start.state, _hold(problem, 1000), 1e-3)
    assert np.abs(run.x[:, :2] - problem.start.q).max() < 1e-9
    assert np.abs(run.x[:, 2:]).max() < 1e-9


def test_with_zero_torque_the_simulator_conserves_energy():
    problem = make_problem()
    arm = problem.arm
    idle = ctl.VirtualSpring(stiffness=(0.0, 0.0), damping=(0.0, 0.0), feedforward=False, gravity_compensation=False)
    x0 = np.array([0.3, 2.0, 1.5, -2.0])
    run = simulate(idle, arm, arm, x0, _hold(problem, 2000), 1e-3)
    assert np.all(run.tau == 0)
    energy = np.array([arm.energy(x[:2], x[2:]) for x in run.x])
    kinetic = max(arm.energies(x[:2], x[2:])[0] for x in run.x)
    assert np.abs(energy - energy[0]).max() / kinetic < 1e-6


def test_reference_holds_the_goal_after_the_plan(plan):
    times = np.array([0.0, plan.duration / 2, plan.duration + 0.3])
    ref = reference(plan, times)
    np.testing.assert_allclose(ref[-1, :2], plan.q[-1])
    np.testing.assert_allclose(ref[-1, 2:6], 0.0)
    np.testing.assert_allclose(ref[-1, 6:8], plan.problem.arm.gravity_torques(plan.q[-1]))
    np.testing.assert_allclose(ref[:, 8:10][0], plan.problem.arm.fk(plan.q[0]))


def test_torques_saturate_at_the_limits():
    limited = armopt.solve(make_problem(limits={"torque": [12.0, 12.0]}))
    result = track(limited, [ctl.VirtualSpring(feedforward=False)])[0]
    assert np.abs(result.run.tau).max() <= 12.0 + 1e-12
    assert result.saturated_time_s > 0


def test_cli_track_writes_tracking_json(tmp_path):
    import json
    import subprocess
    import sys

    from conftest import ROOT

    result = subprocess.run(
        [sys.executable, "-m", "armopt", "track", str(ROOT / "problems" / "reach.yaml"), "--out", str(tmp_path), "--no-figures"],
        capture_output=True, text=True, timeout=600,
    )
    # reach.yaml's spring without feedforward (for contrast, ~25 mm) misses the
    # default tracking.max_rms_m of 5 mm: its files are written, and the exit code says so.
    assert result.returncode == 1, result.stderr
    entries = json.loads((tmp_path / "reach" / "tracking.json").read_text())
    assert len(entries) == 4
    for entry in entries:
        for key in ("kind", "rms_error_m", "max_error_m", "final_error_m", "effort", "status", "failure"):
            assert key in entry
    assert entries[0]["rms_error_m"] < 1e-3
    assert [e["status"] for e in entries] == ["ok", "failed", "ok", "ok"]
    assert "exceeds tracking.max_rms_m" in entries[1]["failure"]


def test_sensor_noise_is_seeded_and_costs_accuracy(plan):
    clean = rms(plan, SPRING).rms_error_m
    noisy = [rms(plan, SPRING, noise=1e-3, seed=s).rms_error_m for s in (1, 1, 2)]
    assert noisy[0] == noisy[1]  # the same seed, the same run
    assert noisy[0] != noisy[2]
    assert min(noisy) > 2 * clean
