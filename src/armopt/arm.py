"""The planar two-link arm: parameters, kinematics, statics and dynamics.

All physics is evaluated through the CasADi functions of :mod:`armopt.dynamics`
(derived once from the energies); this class holds the parameters, converts
inputs and outputs, and adds the closed-form inverse kinematics.

Array inputs accept any sequence of floats; outputs are numpy arrays or floats.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from . import dynamics
from .buffers import Buffered
from .errors import UnreachableError

ELBOWS = ("positive", "negative")

#: Relative tolerance (of l1 + l2) within which a point on the annulus edge
#: counts as reachable; rounding in user input should not make a stretched arm fail.
REACH_TOLERANCE = 1e-9


def _vector(value, name: str, size: int = 2) -> np.ndarray:
    array = np.asarray(value, dtype=float).reshape(-1)
    if array.shape != (size,):
        raise ValueError(f"{name} must have {size} entries, got {array.size}")
    return array


def _column(dm) -> np.ndarray:
    return np.asarray(dm, dtype=float).reshape(-1)


#: :data:`armopt.dynamics.fk` through a function buffer (bit for bit the same):
#: a plain call converts its two arguments for about 25 us, and every problem
#: a batch reads asks it twice (its end points' tips) before it is solved.
_FK = Buffered(dynamics.fk)


@dataclass(frozen=True)
class Arm:
    """A planar two-link arm with absolute link angles (docs/model.md).

    Parameters
    ----------
    lengths: (l1, l2) [m], both > 0.
    masses: (m1, m2) [kg], both > 0; uniform rods.
    gravity: g [m/s^2] >= 0, acting along -y; 0 for a horizontal arm.
    actuation: ``"absolute"`` (motors drive the absolute link angles) or
        ``"relative"`` (shoulder and elbow motors of a serial arm). Every torque
        that goes in or comes out is a motor torque in this actuation.
    link_radius: (r1, r2) [m], both >= 0: each link's half-thickness, the radius
        of its collision capsule (docs/collision.md). No effect on the dynamics.
    payload: (mass [kg], inertia [kg m^2]), both >= 0: a load held at the tip,
        centred on it and turning with link 2; ``inertia`` is about its own
        centre. It enters the energies (docs/model.md, "Payload"), so every
        dynamic quantity below includes it. Default: none, ``(0, 0)``.
    """

    lengths: tuple[float, float] = (1.0, 1.0)
    masses: tuple[float, float] = (1.0, 1.0)
    gravity: float = 9.81
    actuation: str = "absolute"
    link_radius: tuple[float, float] = (0.0, 0.0)
    payload: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self):
        if isinstance(self.gravity, (str, bytes, bool)) or not isinstance(self.gravity, numbers.Real):
            raise ValueError(f"gravity must be a number [m/s^2], got {type(self.gravity).__name__}")
        lengths = tuple(float(v) for v in _vector(self.lengths, "lengths"))
        masses = tuple(float(v) for v in _vector(self.masses, "masses"))
        gravity = float(self.gravity)
        for name, values in (("lengths", lengths), ("masses", masses)):
            if not all(math.isfinite(v) and v > 0 for v in values):
                raise ValueError(f"{name} must be finite and positive, got {list(values)}")
        if not math.isfinite(gravity) or gravity < 0:
            raise ValueError(f"gravity must be finite and >= 0 (it acts along -y), got {gravity}")
        if self.actuation not in dynamics.ACTUATIONS:
            raise ValueError(f"actuation must be one of {', '.join(dynamics.ACTUATIONS)}, got {self.actuation!r}")
        object.__setattr__(self, "lengths", lengths)
        object.__setattr__(self, "masses", masses)
        object.__setattr__(self, "gravity", gravity)
        radius = tuple(float(v) for v in _vector(self.link_radius, "link_radius"))
        if not all(math.isfinite(v) and v >= 0 for v in radius):
            raise ValueError(f"link_radius must be finite and >= 0, got {list(radius)}")
        object.__setattr__(self, "link_radius", radius)
        payload = tuple(float(v) for v in _vector(self.payload, "payload"))
        if not all(math.isfinite(v) and v >= 0 for v in payload):
            raise ValueError(f"payload (mass, inertia) must be finite and >= 0, got {list(payload)}")
        object.__setattr__(self, "payload", payload)

    # ------------------------------------------------------------------ parameters
    @property
    def parameters(self) -> np.ndarray:
        """The parameter vector ``p`` of :mod:`armopt.dynamics`: [l1, l2, m1, m2, g, mp, Ip]."""
        return np.array([*self.lengths, *self.masses, self.gravity, *self.payload])

    @property
    def actuation_matrix(self) -> np.ndarray:
        """``S`` with ``u = S tau`` (generalized forces from motor torques)."""
        return dynamics.actuation_matrix(self.actuation)

    @property
    def reach(self) -> tuple[float, float]:
        """The reachable annulus ``(r_min, r_max) = (|l1 - l2|, l1 + l2)`` [m]."""
        l1, l2 = self.lengths
        return abs(l1 - l2), l1 + l2

    def replace(self, **changes) -> "Arm":
        """A copy with some fields changed (a plant that differs from the model)."""
        fields = {
            "lengths": self.lengths,
            "masses": self.masses,
            "gravity": self.gravity,
            "actuation": self.actuation,
            "link_radius": self.link_radius,
            "payload": self.payload,
        }
        fields.update(changes)
        return Arm(**fields)

    # ------------------------------------------------------------------ kinematics
    def fk(self, q: Sequence[float]) -> np.ndarray:
        """End-effector position (x, y) [m] of absolute angles q [rad] (docs/model.md eq. (FK))."""
        return _FK(_vector(q, "q"), self.parameters)[0].reshape(-1)

    def fk_many(self, q) -> np.ndarray:
        """End-effector positions of many configurations: q shape (n, 2) -> (n, 2) [m]."""
        q = np.asarray(q, dtype=float).reshape(-1, 2)
        return np.asarray(dynamics.fk(q.T, self.parameters)).T.reshape(-1, 2)

    def ee_velocity_many(self, q, qd) -> np.ndarray:
        """End-effector velocities of many states: shapes (n, 2) -> (n, 2) [m/s]."""
        q = np.asarray(q, dtype=float).reshape(-1, 2)
        qd = np.asarray(qd, dtype=float).reshape(-1, 2)
        return np.asarray(dynamics.ee_velocity(q.T, qd.T, self.parameters)).T.reshape(-1, 2)

    def jacobian(self, q: Sequence[float]) -> np.ndarray:
        """2x2 Jacobian ``d(x, y)/d(q1, q2)``, so that ``[xd, yd] = J qd`` (eq. (J))."""
        return np.asarray(dynamics.jacobian(_vector(q, "q"), self.parameters), dtype=float)

    def ee_velocity(self, q: Sequence[float], qd: Sequence[float]) -> np.ndarray:
        """End-effector velocity (xd, yd) [m/s]."""
        return self.jacobian(q) @ _vector(qd, "qd")

    def ik(self, point: Sequence[float], elbow: str = "positive") -> np.ndarray:
        """Absolute angles (q1, q2) [rad] that put the end effector at ``point`` (eq. (IK)).

        ``elbow="positive"`` gives the elbow angle ``theta = q2 - q1`` in [0, pi],
        ``"negative"`` its mirror image in [-pi, 0]; the two branches are mirror
        images about the line from the base to the point. ``q1`` is in (-pi, pi].

        Degenerate cases:
        - on the outer edge (r = l1 + l2) the arm is stretched, theta = 0, and the
          branches coincide; on the inner edge (r = |l1 - l2| > 0) it is folded,
          theta = +pi or -pi. Points within ``REACH_TOLERANCE (l1 + l2)`` outside an
          edge are taken as on it.
        - the base point when l1 == l2 is reached by every q1; armopt returns
          q1 = 0 and theta = +pi (positive) or -pi (negative).

        Raises :class:`armopt.UnreachableError` for a point outside the annulus.
        """
        if elbow not in ELBOWS:
            raise ValueError(f"elbow must be one of {', '.join(ELBOWS)}, got {elbow!r}")
        x, y = _vector(point, "point")
        if not (math.isfinite(x) and math.isfinite(y)):
            raise UnreachableError(f"point ({x}, {y}) is not finite")
        l1, l2 = self.lengths
        r_min, r_max = self.reach
        r = math.hypot(x, y)
        tolerance = REACH_TOLERANCE * r_max
        if r > r_max + tolerance or r < r_min - tolerance:
            raise UnreachableError(
                f"point ({x:g}, {y:g}) is outside the reachable annulus {r_min:g} <= r <= {r_max:g} (r = {r:.6g})"
            )
        sign = 1.0 if elbow == "positive" else -1.0
        if r <= tolerance:  # only possible when l1 == l2: the base point
            return np.array([0.0, sign * math.pi])
        # The textbook theta = acos((r^2 - l1^2 - l2^2) / (2 l1 l2)) loses half the
        # digits near the edges, where acos is steep. The same angle from the
        # half-angle formula tan^2(theta/2) = (1 - cos)/(1 + cos), with both factors
        # written as products of distances to the edges, stays accurate there.
        outer = max(0.0, (r_max - r) * (r_max + r))
        inner = max(0.0, (r - r_min) * (r + r_min))
        theta = sign * 2.0 * math.atan2(math.sqrt(outer), math.sqrt(inner))
        q1 = math.atan2(y, x) - math.atan2(l2 * math.sin(theta), l1 + l2 * math.cos(theta))
        q1 = math.remainder(q1, 2 * math.pi)
        if q1 == -math.pi:
            q1 = math.pi
        return np.array([q1, q1 + theta])

    # ------------------------------------------------------------------ statics
    def motor_torques_from_generalized(self, u: Sequence[float]) -> np.ndarray:
        """Motor torques ``tau = S^-1 u`` that produce generalized forces ``u``."""
        return np.linalg.solve(self.actuation_matrix, _vector(u, "u"))

    def generalized_from_motor_torques(self, tau: Sequence[float]) -> np.ndarray:
        """Generalized forces ``u = S tau`` [N m] of motor torques ``tau``."""
        return self.actuation_matrix @ _vector(tau, "tau")

    def static_torques(self, q: Sequence[float], force: Sequence[float]) -> np.ndarray:
        """Motor torques [N m] with which the arm pushes with ``force`` (Fx, Fy) [N] at its tip.

        ``u = J(q)^T F`` (docs/model.md eq. (S)), then mapped into
        the arm's actuation. Gravity is not included; add :meth:`gravity_torques`.
        """
        return self.motor_torques_from_generalized(self.jacobian(q).T @ _vector(force, "force"))

    def gravity_torques(self, q: Sequence[float]) -> np.ndarray:
        """Motor torques [N m] that hold the arm still against gravity at q."""
        return self.motor_torques_from_generalized(_column(dynamics.gravity(_vector(q, "q"), self.parameters)))

    def spring_force(
        self,
        q: Sequence[float],
        qd: Sequence[float],
        setpoint: Sequence[float],
        stiffness,
        damping,
        setpoint_velocity: Sequence[float] = (0.0, 0.0),
    ) -> np.ndarray:
        """Virtual-spring force [N] ``F = K (x0 - x) + D (xd0 - xd)`` at the end effector.

        The force points towards the set point, so it restores; the sign often
        written, ``F = k (x - x0)``, is the reaction the arm exerts on its surroundings, and
        with it the loop would push the arm away (docs/model.md, "Virtual spring").
        ``stiffness`` [N/m] and ``damping`` [N s/m] are scalars or per-axis pairs.
        """
        error = _vector(setpoint, "setpoint") - self.fk(q)
        error_rate = _vector(setpoint_velocity, "setpoint_velocity") - self.ee_velocity(q, qd)
        return np.asarray(stiffness, dtype=float) * error + np.asarray(damping, dtype=float) * error_rate

    # ------------------------------------------------------------------ dynamics
    def mass_matrix(self, q: Sequence[float]) -> np.ndarray:
        """2x2 mass matrix ``M(q)`` in absolute coordinates [kg m^2] (eq. (M))."""
        return np.asarray(dynamics.mass_matrix(_vector(q, "q"), self.parameters), dtype=float)

    def bias(self, q: Sequence[float], qd: Sequence[float]) -> np.ndarray:
        """Velocity terms ``c(q, qd)`` [N m] of ``M qdd + c + G = u`` (eq. (c))."""
        return _column(dynamics.bias(_vector(q, "q"), _vector(qd, "qd"), self.parameters))

    def gravity_vector(self, q: Sequence[float]) -> np.ndarray:
        """Gravity terms ``G(q) = dV/dq`` [N m] (generalized, not motor, torques) (eq. (G))."""
        return _column(dynamics.gravity(_vector(q, "q"), self.parameters))

    def inverse_dynamics(self, q: Sequence[float], qd: Sequence[float], qdd: Sequence[float]) -> np.ndarray:
        """Motor torques [N m] that give accelerations ``qdd`` [rad/s^2] at (q, qd)."""
        u = dynamics.inverse_dynamics(_vector(q, "q"), _vector(qd, "qd"), _vector(qdd, "qdd"), self.parameters)
        return self.motor_torques_from_generalized(_column(u))

    def forward_dynamics(self, q: Sequence[float], qd: Sequence[float], tau: Sequence[float]) -> np.ndarray:
        """Accelerations ``qdd`` [rad/s^2] under motor torques ``tau`` [N m]."""
        u = self.generalized_from_motor_torques(tau)
        return _column(dynamics.forward_dynamics(_vector(q, "q"), _vector(qd, "qd"), u, self.parameters))

    def energy(self, q: Sequence[float], qd: Sequence[float]) -> float:
        """Total mechanical energy ``K + V`` [J] (eqs. (K), (V))."""
        kinetic, potential = dynamics.energy(_vector(q, "q"), _vector(qd, "qd"), self.parameters)
        return float(kinetic) + float(potential)

    def energies(self, q: Sequence[float], qd: Sequence[float]) -> tuple[float, float]:
        """Kinetic and potential energy ``(K, V)`` [J]."""
        kinetic, potential = dynamics.energy(_vector(q, "q"), _vector(qd, "qd"), self.parameters)
        return float(kinetic), float(potential)
