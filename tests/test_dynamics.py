"""The derived dynamics as physics: closed forms, structure, conservation laws."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from armopt import Arm
from armopt import dynamics


def closed_form(arm: Arm, q, qd):
    """docs/model.md's M, c, G written out independently of the derivation, with
    the payload's terms (eqs. (M_p), (c_p), (G_p)): a point mass mp at the tip adds
    mp l1^2, mp l1 l2 cos, mp l2^2 to M and mp to m2/2 in c and G; its inertia Ip
    about its centre turns with link 2 and adds to M22 alone."""
    (l1, l2), (m1, m2), g = arm.lengths, arm.masses, arm.gravity
    mp, ip = arm.payload
    q1, q2 = q
    qd1, qd2 = qd
    s, c = math.sin(q2 - q1), math.cos(q2 - q1)
    coupling = (m2 / 2 + mp) * l1 * l2
    mass = np.array([[(m1 / 3 + m2 + mp) * l1**2, coupling * c], [coupling * c, (m2 / 3 + mp) * l2**2 + ip]])
    bias = np.array([-coupling * s * qd2**2, coupling * s * qd1**2])
    gravity = np.array([(m1 / 2 + m2 + mp) * g * l1 * math.cos(q1), (m2 / 2 + mp) * g * l2 * math.cos(q2)])
    return mass, bias, gravity


payloads = st.one_of(st.just((0.0, 0.0)), st.tuples(st.floats(0.0, 5.0), st.floats(0.0, 0.5)))
arms = st.builds(
    lambda l1, l2, m1, m2, g, actuation, payload: Arm((l1, l2), (m1, m2), g, actuation, payload=payload),
    st.floats(0.2, 2.0),
    st.floats(0.2, 2.0),
    st.floats(0.1, 10.0),
    st.floats(0.1, 10.0),
    st.sampled_from([0.0, 9.81, 1.62]),
    st.sampled_from(["absolute", "relative"]),
    payloads,
)
angles = st.lists(st.floats(-6.5, 6.5), min_size=2, max_size=2)
rates = st.lists(st.floats(-10, 10), min_size=2, max_size=2)


@settings(max_examples=200, deadline=None)
@given(arms, angles, rates, rates)
def test_derived_dynamics_match_the_closed_form(arm, q, qd, qdd):
    mass, bias, gravity = closed_form(arm, q, qd)
    scale = max(1.0, np.abs(mass).max() * 100)
    np.testing.assert_allclose(arm.mass_matrix(q), mass, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(arm.bias(q, qd), bias, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(arm.gravity_vector(q), gravity, rtol=0, atol=1e-12 * scale)
    # Motor torques in the arm's actuation: u = S tau.
    u = mass @ qdd + bias + gravity
    if arm.actuation == "absolute":
        expected = u
    else:  # u1 = tau_s - tau_e, u2 = tau_e
        expected = np.array([u[0] + u[1], u[1]])
    np.testing.assert_allclose(arm.inverse_dynamics(q, qd, qdd), expected, rtol=0, atol=1e-12 * scale)


def _lagrangian_from_positions():
    """The Euler-Lagrange terms from link 2's centre *position* and the tip's
    (the payload), differentiated by CasADi here: an independent derivation of
    what dynamics.py writes via eq. (K)."""
    import casadi as ca

    q, qd, qdd, p = ca.SX.sym("q", 2), ca.SX.sym("qd", 2), ca.SX.sym("qdd", 2), ca.SX.sym("p", 7)
    l1, l2, m1, m2, g, mp, ip = ca.vertsplit(p)
    centre = ca.vertcat(l1 * ca.cos(q[0]) + l2 / 2 * ca.cos(q[1]), l1 * ca.sin(q[0]) + l2 / 2 * ca.sin(q[1]))
    tip = ca.vertcat(l1 * ca.cos(q[0]) + l2 * ca.cos(q[1]), l1 * ca.sin(q[0]) + l2 * ca.sin(q[1]))
    velocity = ca.jtimes(centre, q, qd)
    tip_velocity = ca.jtimes(tip, q, qd)
    kinetic = 0.5 * m1 * l1**2 / 3 * qd[0] ** 2 + 0.5 * m2 * l2**2 / 12 * qd[1] ** 2 + 0.5 * m2 * ca.dot(velocity, velocity)
    kinetic += 0.5 * mp * ca.dot(tip_velocity, tip_velocity) + 0.5 * ip * qd[1] ** 2
    potential = m1 * g * l1 / 2 * ca.sin(q[0]) + m2 * g * centre[1] + mp * g * tip[1]
    momentum = ca.gradient(kinetic, qd)
    u = ca.mtimes(ca.jacobian(momentum, qd), qdd) + ca.mtimes(ca.jacobian(momentum, q), qd) - ca.gradient(kinetic - potential, q)
    return ca.Function("oracle", [q, qd, qdd, p], [u, kinetic, potential])


ORACLE = _lagrangian_from_positions()


@settings(max_examples=200, deadline=None)
@given(arms, angles, rates, rates)
def test_energies_match_a_derivation_from_the_centre_positions(arm, q, qd, qdd):
    u, kinetic, potential = (np.asarray(v).ravel() for v in ORACLE(q, qd, qdd, arm.parameters))
    scale = max(1.0, float(np.abs(u).max()))
    np.testing.assert_allclose(np.asarray(dynamics.generalized_forces(q, qd, qdd, arm.parameters)).ravel(), u, rtol=0, atol=1e-12 * scale)
    k, v = (float(e) for e in dynamics.energy(q, qd, arm.parameters))
    assert k == pytest.approx(float(kinetic[0]), rel=1e-12, abs=1e-12)
    assert v == pytest.approx(float(potential[0]), rel=1e-12, abs=1e-12)


def test_the_nlps_dynamics_are_compact():
    # eq. (K) in cos(q2 - q1) keeps every NLP evaluation cheap: the position-based
    # derivation needs 169 operations for M qdd + c + G.
    assert dynamics.generalized_forces.n_instructions() < 0.5 * ORACLE.n_instructions()


@settings(max_examples=200, deadline=None)
@given(arms, angles)
def test_mass_matrix_is_symmetric_positive_definite(arm, q):
    mass = arm.mass_matrix(q)
    np.testing.assert_array_equal(mass, mass.T)
    assert np.linalg.eigvalsh(mass).min() > 0


@settings(max_examples=100, deadline=None)
@given(arms, angles, rates)
def test_mdot_minus_2c_is_skew_symmetric(arm, q, qd):
    # With c = C qd and C from the Christoffel symbols, Mdot - 2C is skew. C is
    # built here from finite differences of M, independently of the derivation.
    q, qd = np.array(q), np.array(qd)
    h = 1e-6
    dM = [(arm.mass_matrix(q + h * e) - arm.mass_matrix(q - h * e)) / (2 * h) for e in np.eye(2)]  # dM/dq_k
    christoffel = np.zeros((2, 2))
    for i in range(2):
        for j in range(2):
            christoffel[i, j] = sum(0.5 * (dM[k][i, j] + dM[j][i, k] - dM[i][j, k]) * qd[k] for k in range(2))
    mdot = sum(dM[k] * qd[k] for k in range(2))
    skew = mdot - 2 * christoffel
    np.testing.assert_allclose(skew + skew.T, 0.0, atol=1e-6 * max(1.0, np.abs(mdot).max()))
    np.testing.assert_allclose(christoffel @ qd, arm.bias(q, qd), atol=1e-6 * max(1.0, np.abs(mdot).max()))


@settings(max_examples=100, deadline=None)
@given(arms, angles, rates, rates)
def test_forward_dynamics_inverts_inverse_dynamics(arm, q, qd, qdd):
    tau = arm.inverse_dynamics(q, qd, qdd)
    np.testing.assert_allclose(arm.forward_dynamics(q, qd, tau), qdd, rtol=1e-9, atol=1e-9)


def _integrate(arm, x0, tau_of_t, duration):
    p = arm.parameters
    S = arm.actuation_matrix

    def rhs(t, x):
        u = S @ tau_of_t(t)
        return np.asarray(dynamics.ode(x, u, p)).ravel()

    return solve_ivp(rhs, (0.0, duration), x0, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)


@pytest.mark.parametrize("arm", [Arm(), Arm((1.0, 0.6), (2.0, 0.7), 9.81, "relative"), Arm((0.5, 1.2), (0.3, 1.0), 0.0)])
def test_unforced_motion_conserves_energy(arm):
    x0 = np.array([0.3, 2.0, 1.5, -2.0])
    sol = _integrate(arm, x0, lambda t: np.zeros(2), 5.0)
    assert sol.success
    energies = np.array([arm.energy(x[:2], x[2:]) for x in sol.y.T])
    kinetic = np.array([arm.energies(x[:2], x[2:])[0] for x in sol.y.T])
    # Relative to the energy that sloshes between K and V, itself of order the total.
    scale = max(abs(energies[0]), kinetic.max())
    assert np.abs(energies - energies[0]).max() / scale < 1e-8
    # The test exercises real motion: the elbow angle, on which M depends, swings.
    elbow = sol.y[1] - sol.y[0]
    assert elbow.max() - elbow.min() > 0.5


def _energy_written_out(arm: Arm, x) -> float:
    """K + V [J] of docs/model.md's (K), (V) and the payload's (K_p), (V_p), written
    here from positions and velocities: the rods, and a point mass mp at the tip
    with inertia Ip turning with link 2."""
    (l1, l2), (m1, m2), g = arm.lengths, arm.masses, arm.gravity
    mp, ip = arm.payload
    q1, q2, qd1, qd2 = x
    centre_velocity = np.array([-l1 * math.sin(q1) * qd1 - l2 / 2 * math.sin(q2) * qd2, l1 * math.cos(q1) * qd1 + l2 / 2 * math.cos(q2) * qd2])
    tip_velocity = np.array([-l1 * math.sin(q1) * qd1 - l2 * math.sin(q2) * qd2, l1 * math.cos(q1) * qd1 + l2 * math.cos(q2) * qd2])
    kinetic = (m1 * l1**2 / 6) * qd1**2 + (m2 * l2**2 / 24) * qd2**2 + 0.5 * m2 * centre_velocity @ centre_velocity
    kinetic += 0.5 * mp * tip_velocity @ tip_velocity + 0.5 * ip * qd2**2
    potential = g * (m1 * l1 / 2 * math.sin(q1) + m2 * (l1 * math.sin(q1) + l2 / 2 * math.sin(q2)) + mp * (l1 * math.sin(q1) + l2 * math.sin(q2)))
    return kinetic + potential


@pytest.mark.parametrize("payload", [(0.5, 0.0), (2.0, 0.05)])
def test_unforced_motion_with_a_payload_conserves_the_energy_written_out(payload):
    # The derived ode integrated by DOP853, its energy computed independently here.
    arm = Arm((1.0, 0.7), (1.2, 0.8), 9.81, payload=payload)
    x0 = np.array([0.3, 2.0, 1.5, -2.0])
    sol = _integrate(arm, x0, lambda t: np.zeros(2), 5.0)
    assert sol.success
    energies = np.array([_energy_written_out(arm, x) for x in sol.y.T])
    assert energies[0] == pytest.approx(arm.energy(x0[:2], x0[2:]), rel=1e-12)
    # The payload is felt: without it the same start has another energy, and the
    # motion differs by far more than the drift allowed below.
    bare = arm.replace(payload=(0.0, 0.0))
    assert abs(_energy_written_out(bare, x0) - energies[0]) > 0.1 * abs(energies[0])
    kinetic = max(arm.energies(x[:2], x[2:])[0] for x in sol.y.T)
    assert np.abs(energies - energies[0]).max() / max(abs(energies[0]), kinetic) < 1e-8
    unloaded = _integrate(bare, x0, lambda t: np.zeros(2), 5.0)
    assert np.abs(unloaded.y[:, -1] - sol.y[:, -1]).max() > 0.1


@pytest.mark.parametrize("actuation", ["absolute", "relative"])
def test_power_balance_with_torque(actuation):
    # dE/dt = u . qd = (motor torque) . (motor rate), checked by integrating the power.
    arm = Arm((1.0, 0.8), (1.5, 1.0), 9.81, actuation)
    tau_of_t = lambda t: np.array([3 * math.sin(2 * t), -2 * math.cos(3 * t) + 1])  # noqa: E731
    x0 = np.array([-0.5, 0.4, 0.0, 1.0])
    sol = _integrate(arm, x0, tau_of_t, 3.0)
    times = np.linspace(0, 3.0, 3001)
    states = sol.sol(times)
    power = np.array([arm.generalized_from_motor_torques(tau_of_t(t)) @ x[2:] for t, x in zip(times, states.T)])
    energies = np.array([arm.energy(x[:2], x[2:]) for x in states.T])
    # Simpson's rule of the power against the energy change, over the run.
    from scipy.integrate import simpson

    work = simpson(power, x=times)
    assert energies[-1] - energies[0] == pytest.approx(work, rel=1e-7, abs=1e-8)
    # And pointwise: dE/dt by central differences of E along the dense solution.
    dt = 1e-5
    for t in (0.5, 1.3, 2.7):
        e_plus, e_minus = (arm.energy(*np.split(sol.sol(t + s), [2])) for s in (dt, -dt))
        q_qd = sol.sol(t)
        assert (e_plus - e_minus) / (2 * dt) == pytest.approx(
            arm.generalized_from_motor_torques(tau_of_t(t)) @ q_qd[2:], rel=1e-6, abs=1e-7
        )


def test_relative_actuation_power_is_shoulder_plus_elbow():
    arm = Arm(actuation="relative")
    tau = np.array([2.0, -0.5])
    qd = np.array([0.7, 1.9])
    u = arm.generalized_from_motor_torques(tau)
    assert u @ qd == pytest.approx(tau[0] * qd[0] + tau[1] * (qd[1] - qd[0]))
    np.testing.assert_allclose(arm.motor_torques_from_generalized(u), tau)


def test_the_seed_notes_t2_is_not_what_we_derive():
    # The notes' T2 counts link 2's rotational inertia twice (1/3 + 1/4): guard
    # against anyone "fixing" the model back to it.
    arm = Arm(gravity=0.0)
    q = np.array([0.0, 0.0])
    tau = arm.inverse_dynamics(q, (0, 0), (0.0, 1.0))
    assert tau[1] == pytest.approx(1 / 3)
    assert tau[1] != pytest.approx(1 / 3 + 1 / 4)
