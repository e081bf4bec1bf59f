"""The audit: what a plan does between the nodes, checked densely, and an
independent open-loop replay of its torques."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import dynamics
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
    likewise [rad/s].
    """

    max_defect: float
    violations: dict
    replay_error: float
    replay_velocity_error: float
    samples_per_interval: int

    @property
    def max_violation(self) -> float:
        return max(self.violations.values(), default=0.0)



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
    if plan_problem.obstacles:
        tip = arm.fk_many(x[:, :2])
        violations["obstacle"] = float(max((o.radius - np.hypot(*(tip - o.center).T)).max() for o in plan_problem.obstacles))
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
    )
