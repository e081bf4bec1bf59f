"""The audit: what a plan does between the nodes, checked densely, and an
independent open-loop replay of its torques."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import dynamics, geometry
from .integrate import integrate_torques
from .problem import Problem
from .trajectory import Trajectory


@dataclass
class Audit:
    """What the plan does between the nodes, checked densely.

    ``max_defect``: largest ``|xdot_interp - f(x, tau)|`` over the samples
    [rad/s for the angle rows, rad/s^2 for the rate rows]; ``violations``: the
    worst excess of each constraint [N m, rad/s, rad, m] (<= 0 is satisfied);
    ``replay_error``: largest angle error at the goal [rad] when the plan's
    torques are replayed open loop from the start state; ``replay_velocity_error``
    likewise [rad/s]. ``contact``: with obstacles, the smallest signed clearance
    [m] between the bodies (link capsules, or the tip) and the obstacles along
    the interpolant, and where (body, obstacle, time); ``violations["obstacle"]``
    is minus that clearance.
    """

    max_defect: float
    violations: dict
    replay_error: float
    replay_velocity_error: float
    samples_per_interval: int
    contact: geometry.Contact | None = None

    @property
    def clearance(self) -> float:
        """The smallest clearance [m] from the obstacles (+inf without any)."""
        return self.contact.clearance if self.contact is not None else float("inf")

    @property
    def max_violation(self) -> float:
        return max(self.violations.values(), default=0.0)



#: samples per interval of the dense obstacle check (exact distances at each)
OBSTACLE_SAMPLES = 40

#: the clearance [m] below which a plan collides (the audit's figure of issue 12)
CLEARANCE_TOLERANCE = 1e-4


def obstacle_contact(problem: Problem, trajectory: Trajectory, samples_per_interval: int = OBSTACLE_SAMPLES):
    """The smallest clearance along the scheme's interpolant and where (:class:`geometry.Contact`)."""
    if not problem.obstacles:
        return None
    t = trajectory.sample(samples_per_interval)
    return geometry.closest(problem, trajectory.state(t)[:, :2], t)


def audit(plan_problem: Problem, trajectory: Trajectory, goal: np.ndarray, samples_per_interval: int = 10) -> Audit:
    """Check a trajectory densely between the nodes and replay its torques (see :class:`Audit`)."""
    arm = plan_problem.arm
    t = trajectory.sample(samples_per_interval)
    x, xdot, tau = trajectory.state(t), trajectory.state_rate(t), trajectory.torque(t)
    u = tau @ arm.actuation_matrix.T
    f = np.asarray(dynamics.ode(x.T, u.T, arm.parameters)).T  # column-wise over the samples
    defect = float(np.abs(xdot - f).max())
    limits = plan_problem.limits
    violations = {}
    if limits.torque is not None:
        violations["torque"] = float((np.abs(tau) - np.array(limits.torque)).max())
    if limits.velocity is not None:
        violations["velocity"] = float((np.abs(x[:, 2:]) - np.array(limits.velocity)).max())
    if limits.elbow is not None:
        theta = x[:, 1] - x[:, 0]
        violations["elbow"] = float(max((limits.elbow[0] - theta).max(), (theta - limits.elbow[1]).max()))
    contact = obstacle_contact(plan_problem, trajectory)
    if contact is not None:
        violations["obstacle"] = -contact.clearance
    # Open-loop replay through RK4 at a step far below the mesh's.
    N = len(trajectory.state_poly.breaks) - 1
    steps = max(400, 8 * N)
    times = np.linspace(0.0, trajectory.duration, steps + 1)
    replay = integrate_torques(arm, x[0], times, trajectory.torque, substeps=1)
    end = replay[-1]
    return Audit(
        max_defect=defect,
        violations=violations,
        replay_error=float(np.abs(end[:2] - goal[:2]).max()),
        replay_velocity_error=float(np.abs(end[2:] - goal[2:]).max()),
        samples_per_interval=samples_per_interval,
        contact=contact,
    )
