"""Tracking controllers: state and reference in, motor torques out.

Each controller is a CasADi expression builder, so the closed loop runs as one
compiled function (:mod:`armopt.simulate`). All use the *model* arm (the one
the plan was made for) and map generalized forces to motor torques through
the model's one actuation mapping ``tau = S^-1 u``.

The reference at each tick (:class:`Reference`): planned angles ``q_d``
[rad], rates ``qd_d`` [rad/s], accelerations ``qdd_d`` [rad/s^2], motor
torques ``tau_d`` [N m], end-effector point ``x_d`` [m] and velocity
``xd_d`` [m/s].

Gravity compensation and feedforward combine without counting gravity twice:
the plan's torques already hold the arm against gravity at the planned
configuration, so with feedforward, gravity compensation adds only the
difference ``G(q) - G(q_d)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import dynamics

REFERENCE_SIZE = 12  # q_d(2) qd_d(2) qdd_d(2) tau_d(2) x_d(2) xd_d(2)


def split_reference(ref):
    return ref[0:2], ref[2:4], ref[4:6], ref[6:8], ref[8:10], ref[10:12]


def _pair(value, default) -> np.ndarray:
    value = default if value is None else value
    return np.broadcast_to(np.asarray(value, dtype=float), (2,)).copy()


@dataclass(frozen=True)
class VirtualSpring:
    """Cartesian stiffness and damping about the plan's moving point (docs/model.md):
    ``F = K (x_d - x) + D (xd_d - xd)`` [N], ``u = J^T F``; stiffness [N/m] and
    damping [N s/m] per axis."""

    stiffness: tuple = (400.0, 400.0)
    damping: tuple = (40.0, 40.0)
    feedforward: bool = True
    gravity_compensation: bool = True
    kind: str = "virtual-spring"

    def torques(self, x, ref, p, S_inv):
        q, qd = x[:2], x[2:]
        q_d, _, _, tau_d, x_d, xd_d = split_reference(ref)
        J = dynamics.jacobian(q, p)
        force = ca.DM(self.stiffness) * (x_d - dynamics.fk(q, p)) + ca.DM(self.damping) * (xd_d - ca.mtimes(J, qd))
        u = ca.mtimes(J.T, force)
        return _finish(self, u, q, q_d, tau_d, p, S_inv)

    def label(self):
        return f"virtual-spring K={_g(self.stiffness)} D={_g(self.damping)}{_flags(self)}"


@dataclass(frozen=True)
class JointPD:
    """PD on the absolute joint angles: ``u = Kp (q_d - q) + Kd (qd_d - qd)`` [N m]."""

    kp: tuple = (200.0, 200.0)
    kd: tuple = (20.0, 20.0)
    feedforward: bool = True
    gravity_compensation: bool = False
    kind: str = "joint-pd"

    def torques(self, x, ref, p, S_inv):
        q, qd = x[:2], x[2:]
        q_d, qd_d, _, tau_d, _, _ = split_reference(ref)
        u = ca.DM(self.kp) * (q_d - q) + ca.DM(self.kd) * (qd_d - qd)
        return _finish(self, u, q, q_d, tau_d, p, S_inv)

    def label(self):
        return f"joint-pd Kp={_g(self.kp)} Kd={_g(self.kd)}{_flags(self)}"


@dataclass(frozen=True)
class ComputedTorque:
    """Inverse dynamics of the model with PD on the joint error:
    ``u = M(q) (qdd_d + Kp e + Kd edot) + c(q, qd) + G(q)``; gains [1/s^2], [1/s]."""

    kp: tuple = (100.0, 100.0)
    kd: tuple = (20.0, 20.0)
    feedforward: bool = True
    gravity_compensation: bool = True
    kind: str = "computed-torque"

    def torques(self, x, ref, p, S_inv):
        q, qd = x[:2], x[2:]
        q_d, qd_d, qdd_d, _, _, _ = split_reference(ref)
        command = qdd_d + ca.DM(self.kp) * (q_d - q) + ca.DM(self.kd) * (qd_d - qd)
        return ca.mtimes(S_inv, dynamics.inverse_dynamics(q, qd, command, p))

    def label(self):
        return f"computed-torque Kp={_g(self.kp)} Kd={_g(self.kd)}"


def _finish(controller, u, q, q_d, tau_d, p, S_inv):
    if controller.gravity_compensation:
        u = u + dynamics.gravity(q, p) - (dynamics.gravity(q_d, p) if controller.feedforward else 0)
    tau = ca.mtimes(S_inv, u)
    return tau + tau_d if controller.feedforward else tau


def _g(pair) -> str:
    a, b = pair
    return f"{a:g}" if a == b else f"[{a:g}, {b:g}]"


def _flags(controller) -> str:
    flags = []
    flags.append("ff" if controller.feedforward else "no ff")
    if controller.gravity_compensation:
        flags.append("gc")
    return " (" + ", ".join(flags) + ")"


def from_spec(spec) -> "VirtualSpring | JointPD | ComputedTorque":
    """A controller from a problem file's ``tracking.controllers`` entry."""
    get = spec.get
    if spec.kind == "virtual-spring":
        return VirtualSpring(
            tuple(_pair(get("stiffness"), 400.0)),
            tuple(_pair(get("damping"), 40.0)),
            bool(get("feedforward", True)),
            bool(get("gravity_compensation", True)),
        )
    if spec.kind == "joint-pd":
        return JointPD(
            tuple(_pair(get("kp"), 200.0)),
            tuple(_pair(get("kd"), 20.0)),
            bool(get("feedforward", True)),
            bool(get("gravity_compensation", False)),
        )
    return ComputedTorque(tuple(_pair(get("kp"), 100.0)), tuple(_pair(get("kd"), 20.0)))


DEFAULTS = (VirtualSpring(), JointPD(), ComputedTorque())


def stability_limit(controller, arm, configurations, dt: float, safety: float = 2.0) -> list[str]:
    """Warnings where the digital loop at step ``dt`` is likely unstable.

    For a mass ``m`` under a zero-order-held spring ``K`` and damper ``D``, the
    exact discretisation is stable iff ``D dt / m < 2`` and ``K dt < 2 D``
    (Jury's test on the 2x2 step matrix). armopt applies it per axis with the
    lightest effective mass seen along the plan: the Cartesian mass
    ``(J M^-1 J^T)^-1`` for the spring, ``M`` for joint PD, 1 for computed
    torque, with a safety factor ``safety`` (1: the exact test, which warns
    only for a loop that is unstable).
    """
    warnings = []
    if isinstance(controller, ComputedTorque):
        masses = [1.0]
        k, d = np.array(controller.kp), np.array(controller.kd)
        units = ("1/s", "1/s^2", "")
    else:
        masses = []
        for q in configurations:
            M = arm.mass_matrix(q)
            if isinstance(controller, VirtualSpring):
                J = arm.jacobian(q)
                masses.append(float(np.linalg.eigvalsh(np.linalg.inv(J @ np.linalg.solve(M, J.T) + 1e-12 * np.eye(2))).min()))
            else:
                masses.append(float(np.linalg.eigvalsh(M).min()))
        k = np.array(controller.stiffness if isinstance(controller, VirtualSpring) else controller.kp)
        d = np.array(controller.damping if isinstance(controller, VirtualSpring) else controller.kd)
        units = ("N s/m", "N/m", " kg") if isinstance(controller, VirtualSpring) else ("N m s/rad", "N m/rad", " kg m^2")
    m = min(masses)
    if np.any(d * dt / m > 2.0 / safety):
        warnings.append(
            f"damping {d.max():g} {units[0]} is too high for the control period {dt * 1e3:g} ms: the loop is likely unstable "
            f"above {2.0 / safety * m / dt:.3g} {units[0]} (lightest effective mass {m:.3g}{units[2]})"
        )
    if np.any(k * dt > 2.0 * d / safety):
        warnings.append(
            f"stiffness {k.max():g} {units[1]} is too high for the control period {dt * 1e3:g} ms and damping {d.min():g} {units[0]}: "
            f"the loop is likely unstable above {2.0 * d.min() / safety / dt:.3g} {units[1]}"
        )
    return warnings
