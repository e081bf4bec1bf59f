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
    ``cos(q2 - q1)``: the same energy as differentiating its centre's position,
    but the derivatives below come out in a third of the operations (169 -> 65
    for ``M qdd + c + G``), which is what every NLP evaluation pays for.
    ``tests/test_dynamics.py`` checks them against the position-based derivation.
    """
    l1, l2, m1, m2, g, mp, Ip = ca.vertsplit(p)
    q1, q2 = q[0], q[1]
    qd1, qd2 = qd[0], qd[1]
    vc2_squared = l1**2 * qd1**2 + (l2 / 2) ** 2 * qd2**2 + l1 * l2 * qd1 * qd2 * ca.cos(q2 - q1)
    tip_squared = l1**2 * qd1**2 + l2**2 * qd2**2 + 2 * l1 * l2 * qd1 * qd2 * ca.cos(q2 - q1)
    kinetic = (
        0.5 * (m1 * l1**2 / 3) * qd1**2  # link 1: rotation about the pivot
        + 0.5 * (m2 * l2**2 / 12) * qd2**2  # link 2: rotation about its centre
        + 0.5 * m2 * vc2_squared  # link 2: translation of its centre
        + 0.5 * mp * tip_squared + 0.5 * Ip * qd2**2  # the payload: translation of the tip, rotation with link 2
    )
    potential = (
        m1 * g * (l1 / 2) * ca.sin(q1)
        + m2 * g * (l1 * ca.sin(q1) + l2 / 2 * ca.sin(q2))
        + mp * g * (l1 * ca.sin(q1) + l2 * ca.sin(q2))
    )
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
