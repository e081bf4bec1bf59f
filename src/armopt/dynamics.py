"""The two-link arm's kinematics and Lagrangian dynamics, derived once in CasADi.

This module is the single source of truth for the physics. Everything is built
from two scalar expressions, the kinetic energy ``K(q, qd)`` and the potential
energy ``V(q)`` (docs/model.md, eqs. (K) and (V)), and from the end-effector
position (eq. (FK)); the mass matrix, the velocity and gravity terms and the
Jacobian are obtained by automatic differentiation, never typed in.

The results are CasADi ``Function`` objects with SX inside, so the planner can
embed them symbolically in its NLP (they inline to SX), and the simulator and
:class:`armopt.Arm` can call them numerically.

Conventions (docs/model.md):

- ``q``: shape (2,), order [q1, q2], absolute link angles from the +x axis [rad].
- ``qd``: shape (2,), absolute angular velocities [rad/s].
- ``u``: shape (2,), generalized forces conjugate to the absolute angles [N m].
- ``tau``: shape (2,), motor torques in the arm's actuation [N m]; ``u = S tau``
  with ``S`` from :func:`actuation_matrix`.
- ``p``: shape (7,), arm parameters, order [l1, l2, m1, m2, g, mp, Ip],
  units [m, m, kg, kg, m/s^2, kg, kg m^2]: ``mp`` and ``Ip`` are the payload
  held at the tip, its mass and its moment of inertia about its own centre
  (docs/model.md, "Payload"; both 0 without one).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

ACTUATIONS = ("absolute", "relative")

#: Number of arm parameters in ``p`` and their order.
PARAMETER_NAMES = ("l1", "l2", "m1", "m2", "g", "mp", "Ip")


def actuation_matrix(actuation: str) -> np.ndarray:
    """The map ``S`` from motor torques to generalized forces, ``u = S tau``.

    - ``absolute``: both motors drive absolute link angles, ``S = I``.
    - ``relative``: shoulder motor between ground and link 1, elbow motor between
      the links, ``u1 = tau_s - tau_e``, ``u2 = tau_e`` (docs/model.md, eq. (A)).
      Power check: ``u . qd = tau_s qd1 + tau_e (qd2 - qd1)``.

    This is the only place where the two actuations differ.
    """
    if actuation == "absolute":
        return np.eye(2)
    if actuation == "relative":
        return np.array([[1.0, -1.0], [0.0, 1.0]])
    raise ValueError(f"actuation must be one of {ACTUATIONS}, got {actuation!r}")


def _energies(q, qd, p):
    """Kinetic and potential energy, docs/model.md eqs. (K) and (V), with the
    payload's terms (K_p) and (V_p): a body of mass ``mp`` centred on the tip and
    held rigidly by link 2, so it turns at ``qd2`` (inertia ``Ip`` about its centre).

    Link 2's speed is written with eq. (K)'s ``|vc2|^2`` in terms of
    ``cos(q2 - q1)``, and the tip's likewise, with the terms gathered by the
    velocity products they multiply: the same energy as differentiating the
    centres' positions, but the derivatives below come out in a third of the
    operations, which is what every NLP evaluation pays for.
    ``tests/test_dynamics.py`` checks them against the position-based derivation.
    """
    l1, l2, m1, m2, g, mp, Ip = ca.vertsplit(p)
    q1, q2 = q[0], q[1]
    qd1, qd2 = qd[0], qd[1]
    # Each body's terms, gathered by the velocity products they multiply (the
    # coefficients depend on p alone, so every state-dependent term is computed
    # once): link 1 turns about the pivot, m1 l1^2 / 3; link 2 turns about its
    # centre, m2 l2^2 / 12, and its centre moves, m2 |vc2|^2 with
    # |vc2|^2 = l1^2 qd1^2 + (l2/2)^2 qd2^2 + l1 l2 qd1 qd2 cos(q2 - q1); the
    # payload moves with the tip, mp |v_tip|^2 with |v_tip|^2 = l1^2 qd1^2 +
    # l2^2 qd2^2 + 2 l1 l2 qd1 qd2 cos(q2 - q1), and turns with link 2, Ip.
    inertia1 = (m1 / 3 + m2 + mp) * l1**2
    inertia2 = (m2 / 12 + m2 / 4 + mp) * l2**2 + Ip
    coupling = (m2 / 2 + mp) * l1 * l2
    kinetic = 0.5 * inertia1 * qd1**2 + 0.5 * inertia2 * qd2**2 + coupling * qd1 * qd2 * ca.cos(q2 - q1)
    # The heights of link 1's centre, link 2's centre and the tip (the payload).
    potential = g * ((m1 / 2 + m2 + mp) * l1 * ca.sin(q1) + (m2 / 2 + mp) * l2 * ca.sin(q2))
    return kinetic, potential


def _build():
    q = ca.SX.sym("q", 2)
    qd = ca.SX.sym("qd", 2)
    u = ca.SX.sym("u", 2)
    acc = ca.SX.sym("qdd", 2)
    p = ca.SX.sym("p", len(PARAMETER_NAMES))
    l1, l2 = p[0], p[1]

    end_effector = ca.vertcat(l1 * ca.cos(q[0]) + l2 * ca.cos(q[1]), l1 * ca.sin(q[0]) + l2 * ca.sin(q[1]))
    jac = ca.jacobian(end_effector, q)

    kinetic, potential = _energies(q, qd, p)
    lagrangian = kinetic - potential
    # Euler-Lagrange: d/dt(dL/dqd) - dL/dq = u, with
    # d/dt(dL/dqd) = M qdd + (d(dL/dqd)/dq) qd  and  dL/dq = dK/dq - dV/dq.
    momentum = ca.gradient(lagrangian, qd)
    mass = ca.jacobian(momentum, qd)
    bias = ca.mtimes(ca.jacobian(momentum, q), qd) - ca.gradient(kinetic, q)
    gravity = ca.gradient(potential, q)
    # The Hessian is symmetric in exact arithmetic; averaging makes the two
    # off-diagonal entries the same floating-point number as well.
    mass = 0.5 * (mass + mass.T)

    rhs = u - bias - gravity
    # Cramer's rule for the 2x2 solve keeps the expression graph small and exact.
    det = mass[0, 0] * mass[1, 1] - mass[0, 1] * mass[1, 0]
    qdd = ca.vertcat(
        (mass[1, 1] * rhs[0] - mass[0, 1] * rhs[1]) / det,
        (mass[0, 0] * rhs[1] - mass[1, 0] * rhs[0]) / det,
    )
    x = ca.vertcat(q, qd)

    opts = {"cse": True}
    return {
        "fk": ca.Function("fk", [q, p], [end_effector], ["q", "p"], ["xy"], opts),
        "jacobian": ca.Function("jacobian", [q, p], [jac], ["q", "p"], ["J"], opts),
        "ee_velocity": ca.Function("ee_velocity", [q, qd, p], [ca.mtimes(jac, qd)], ["q", "qd", "p"], ["xyd"], opts),
        "mass_matrix": ca.Function("mass_matrix", [q, p], [mass], ["q", "p"], ["M"], opts),
        "bias": ca.Function("bias", [q, qd, p], [bias], ["q", "qd", "p"], ["c"], opts),
        "gravity": ca.Function("gravity", [q, p], [gravity], ["q", "p"], ["G"], opts),
        "forward_dynamics": ca.Function("forward_dynamics", [q, qd, u, p], [qdd], ["q", "qd", "u", "p"], ["qdd"], opts),
        "generalized_forces": ca.Function(
            "generalized_forces", [q, qd, acc, p], [ca.mtimes(mass, acc) + bias + gravity], ["q", "qd", "qdd", "p"], ["u"], opts
        ),
        "ode": ca.Function("ode", [x, u, p], [ca.vertcat(qd, qdd)], ["x", "u", "p"], ["xdot"], opts),
        "energy": ca.Function(
            "energy", [q, qd, p], [kinetic, potential], ["q", "qd", "p"], ["kinetic", "potential"], opts
        ),
    }


_F = _build()

fk = _F["fk"]
jacobian = _F["jacobian"]
ee_velocity = _F["ee_velocity"]
mass_matrix = _F["mass_matrix"]
bias = _F["bias"]
gravity = _F["gravity"]
forward_dynamics = _F["forward_dynamics"]
#: ``u = M(q) qdd + c(q, qd) + G(q)`` as one Function; like every Function here it
#: also takes horizontally stacked arguments, evaluating each column.
generalized_forces = _F["generalized_forces"]
ode = _F["ode"]
energy = _F["energy"]


def inverse_dynamics(q, qd, qdd, p):
    """Generalized forces ``u = M(q) qdd + c(q, qd) + G(q)`` (docs/model.md, eq. (EL)).

    Works on numbers and on CasADi symbols alike.
    """
    return ca.mtimes(mass_matrix(q, p), qdd) + bias(q, qd, p) + gravity(q, p)
