"""Kinematics and statics as geometry: closed forms, mirror symmetry, finite differences."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import armopt
from armopt import Arm, UnreachableError

lengths = st.floats(0.2, 2.0)


@st.composite
def arm_and_point(draw):
    l1, l2 = draw(lengths), draw(lengths)
    r_min, r_max = abs(l1 - l2), l1 + l2
    # Stay a little inside the annulus so that the test probes the interior;
    # the edges have their own tests below.
    r = draw(st.floats(r_min + 1e-6 * r_max, r_max * (1 - 1e-6)))
    phi = draw(st.floats(-math.pi, math.pi))
    return Arm(lengths=(l1, l2)), np.array([r * math.cos(phi), r * math.sin(phi)])


@settings(max_examples=300, deadline=None)
@given(arm_and_point(), st.sampled_from(["positive", "negative"]))
def test_fk_of_ik_is_the_point(case, elbow):
    arm, point = case
    q = arm.ik(point, elbow)
    np.testing.assert_allclose(arm.fk(q), point, atol=1e-9 * sum(arm.lengths))
    theta = q[1] - q[0]
    if elbow == "positive":
        assert -1e-12 <= theta <= math.pi + 1e-12
    else:
        assert -math.pi - 1e-12 <= theta <= 1e-12
    assert -math.pi < q[0] <= math.pi


@settings(max_examples=200, deadline=None)
@given(arm_and_point())
def test_branches_are_mirror_images_about_the_base_to_point_line(case):
    arm, point = case
    phi = math.atan2(point[1], point[0])
    positive, negative = arm.ik(point, "positive"), arm.ik(point, "negative")
    # Reflecting about the line at angle phi maps an absolute angle a to 2 phi - a.
    for a, b in zip(positive, negative):
        assert math.remainder(a + b - 2 * phi, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    # ... and the elbow points also mirror: same distance from the line, other side.
    l1 = arm.lengths[0]
    elbow_p = l1 * np.array([math.cos(positive[0]), math.sin(positive[0])])
    elbow_n = l1 * np.array([math.cos(negative[0]), math.sin(negative[0])])
    direction = np.array([math.cos(phi), math.sin(phi)])
    cross = lambda v: direction[0] * v[1] - direction[1] * v[0]  # noqa: E731
    assert cross(elbow_p) == pytest.approx(-cross(elbow_n), abs=1e-9)
    assert elbow_p @ direction == pytest.approx(elbow_n @ direction, abs=1e-9)


def test_ik_in_every_quadrant_matches_the_closed_form():
    # The seed's tan^-1(y/x) is wrong for x < 0; atan2 is right in all four quadrants.
    arm = Arm(lengths=(1.0, 0.8))
    for point in [(1.1, 0.7), (-1.1, 0.7), (-1.1, -0.7), (1.1, -0.7), (0.0, 1.5), (-1.5, 0.0)]:
        for elbow in ("positive", "negative"):
            q = arm.ik(point, elbow)
            x = math.cos(q[0]) + 0.8 * math.cos(q[1])
            y = math.sin(q[0]) + 0.8 * math.sin(q[1])
            assert (x, y) == pytest.approx(point, abs=1e-12)


@pytest.mark.parametrize("point", [(2.5, 0.0), (0.0, -3.0), (1.5, 1.5), (0.1, 0.0)])
def test_unreachable_points_raise_with_the_point_and_annulus(point):
    arm = Arm(lengths=(1.0, 0.7))
    with pytest.raises(UnreachableError) as info:
        arm.ik(point)
    message = str(info.value)
    assert f"({point[0]:g}, {point[1]:g})" in message
    assert "0.3 <= r <= 1.7" in message


def test_annulus_edges():
    arm = Arm(lengths=(1.0, 0.7))
    stretched = arm.ik((0.0, 1.7))
    assert stretched == pytest.approx([math.pi / 2, math.pi / 2])
    np.testing.assert_allclose(arm.ik((0.0, 1.7), "negative"), stretched, atol=1e-12)
    assert abs(np.linalg.det(arm.jacobian(stretched))) < 1e-12
    folded = arm.ik((0.3, 0.0), "positive")
    assert folded[1] - folded[0] == pytest.approx(math.pi)
    np.testing.assert_allclose(arm.fk(folded), (0.3, 0.0), atol=1e-12)
    # Rounding just outside the edge is accepted, a real miss is not.
    np.testing.assert_allclose(arm.fk(arm.ik((1.7 * (1 + 1e-12), 0.0))), (1.7, 0.0), atol=1e-9)
    with pytest.raises(UnreachableError):
        arm.ik((1.7 * (1 + 1e-6), 0.0))


def test_base_point_of_equal_links():
    arm = Arm(lengths=(0.5, 0.5))
    for elbow, theta in (("positive", math.pi), ("negative", -math.pi)):
        q = arm.ik((0.0, 0.0), elbow)
        assert q[0] == 0.0 and q[1] - q[0] == pytest.approx(theta)
        np.testing.assert_allclose(arm.fk(q), (0.0, 0.0), atol=1e-12)


def test_bad_elbow_and_non_finite_points():
    arm = Arm()
    with pytest.raises(ValueError, match="elbow"):
        arm.ik((1.0, 0.0), "up")
    with pytest.raises(UnreachableError, match="not finite"):
        arm.ik((float("nan"), 0.0))


@settings(max_examples=100, deadline=None)
@given(st.floats(-4, 4), st.floats(-4, 4), lengths, lengths)
def test_jacobian_matches_central_finite_differences(q1, q2, l1, l2):
    arm = Arm(lengths=(l1, l2))
    q = np.array([q1, q2])
    h = 1e-6
    numeric = np.column_stack([(arm.fk(q + h * e) - arm.fk(q - h * e)) / (2 * h) for e in np.eye(2)])
    np.testing.assert_allclose(arm.jacobian(q), numeric, atol=1e-8)
    # ... and against the closed form of docs/model.md eq. (J).
    closed = np.array([[-l1 * math.sin(q1), -l2 * math.sin(q2)], [l1 * math.cos(q1), l2 * math.cos(q2)]])
    np.testing.assert_allclose(arm.jacobian(q), closed, atol=1e-14)


@pytest.mark.parametrize("actuation", ["absolute", "relative"])
def test_static_torques_do_the_work_of_the_force(actuation):
    # Virtual work: motor power tau . (motor rates) equals F . (tip velocity).
    arm = Arm(lengths=(0.9, 0.6), actuation=actuation)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q, qd, force = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2) * 10
        tau = arm.static_torques(q, force)
        motor_rates = qd if actuation == "absolute" else np.array([qd[0], qd[1] - qd[0]])
        assert tau @ motor_rates == pytest.approx(force @ arm.ee_velocity(q, qd), rel=1e-12, abs=1e-12)


def test_spring_force_restores_towards_the_setpoint():
    arm = Arm()
    q = arm.ik((1.0, 0.5))
    force = arm.spring_force(q, (0, 0), setpoint=(1.1, 0.4), stiffness=100.0, damping=0.0)
    np.testing.assert_allclose(force, [10.0, -10.0], atol=1e-9)
    # Damping opposes the tip's own velocity.
    qd = np.array([0.3, -0.2])
    damped = arm.spring_force(q, qd, setpoint=arm.fk(q), stiffness=(50.0, 80.0), damping=(4.0, 4.0))
    np.testing.assert_allclose(damped, -4.0 * arm.ee_velocity(q, qd), atol=1e-12)


def test_gravity_torques_hold_the_arm_still():
    for actuation in ("absolute", "relative"):
        arm = Arm(lengths=(1.0, 0.8), masses=(2.0, 1.5), actuation=actuation)
        q = arm.ik((0.7, 0.9))
        np.testing.assert_allclose(arm.forward_dynamics(q, (0, 0), arm.gravity_torques(q)), 0.0, atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"lengths": (0.0, 1.0)}, "lengths"),
        ({"lengths": (1.0, -1.0)}, "lengths"),
        ({"lengths": (1.0, float("inf"))}, "lengths"),
        ({"lengths": (1.0,)}, "lengths"),
        ({"masses": (1.0, 0.0)}, "masses"),
        ({"masses": (float("nan"), 1.0)}, "masses"),
        ({"gravity": -9.81}, "gravity"),
        ({"gravity": float("nan")}, "gravity"),
        ({"actuation": "belt"}, "actuation"),
    ],
)
def test_bad_arm_parameters_raise_clear_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Arm(**kwargs)


def test_arm_is_frozen_and_normalises_sequences():
    arm = Arm(lengths=[1, 2], masses=np.array([3, 4]))
    assert arm.lengths == (1.0, 2.0) and arm.masses == (3.0, 4.0)
    with pytest.raises(AttributeError):
        arm.gravity = 0.0  # type: ignore[misc]
    assert armopt.Arm is Arm
