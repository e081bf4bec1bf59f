"""Figures. They read plans and tracking results and never solve anything.

Built on matplotlib's object-oriented API (``Figure``), so no display or
backend choice is needed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from .planner import Plan

COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")


def _save(fig: Figure, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.stem}.tmp{path.suffix}")
    fig.savefig(temporary, dpi=110, bbox_inches="tight")
    temporary.replace(path)
    return path


def _limit_lines(ax, limit, colour="0.4"):
    if limit is None:
        return
    for i, value in enumerate(np.atleast_1d(limit)):
        style = "--" if i == 0 else ":"
        ax.axhline(value, color=colour, lw=0.8, ls=style)
        ax.axhline(-value, color=colour, lw=0.8, ls=style)


def plot_joints(plan: Plan, path: Path) -> Path:
    """Joint angles, velocities and motor torques against time, limits dashed."""
    traj = plan.trajectory
    t = traj.sample(10)
    x, tau = traj.state(t), traj.torque(t)
    fig = Figure(figsize=(7.5, 7.0))
    axes = fig.subplots(3, 1, sharex=True)
    labels = ("1", "2")
    for i in range(2):
        axes[0].plot(t, x[:, i], color=COLOURS[i], label=f"q{labels[i]}")
        axes[0].plot(plan.t, plan.q[:, i], ".", color=COLOURS[i], ms=3)
        axes[1].plot(t, x[:, 2 + i], color=COLOURS[i], label=f"qd{labels[i]}")
        axes[2].plot(t, tau[:, i], color=COLOURS[i], label=f"tau{labels[i]}")
        axes[2].plot(plan.t, plan.tau[:, i], ".", color=COLOURS[i], ms=3)
    limits = plan.problem.limits
    _limit_lines(axes[1], limits.velocity)
    _limit_lines(axes[2], limits.torque)
    if limits.elbow is not None:
        axes[0].plot(t, x[:, 1] - x[:, 0], color="0.5", lw=0.8, label="q2 - q1")
        for bound in limits.elbow:
            axes[0].axhline(bound, color="0.4", lw=0.8, ls="--")
    actuation = plan.problem.arm.actuation
    axes[0].set_ylabel("absolute angle [rad]")
    axes[1].set_ylabel("angular velocity [rad/s]")
    axes[2].set_ylabel(f"motor torque [N m]\n({actuation} actuation)")
    axes[2].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(
        f"{plan.problem.name}: {plan.status}, cost {plan.cost:.4g}, T = {plan.duration:.3g} s "
        f"({plan.method}, N = {plan.intervals}; dots: nodes)",
        fontsize=10,
    )
    return _save(fig, path)


def draw_workspace(ax, problem, extra_margin: float = 0.1):
    """The reachable annulus, the base and the obstacles, with equal axes."""
    r_min, r_max = problem.arm.reach
    ax.add_patch(Circle((0, 0), r_max, fill=False, color="0.6", lw=0.8, ls="--"))
    if r_min > 0:
        ax.add_patch(Circle((0, 0), r_min, fill=False, color="0.6", lw=0.8, ls="--"))
    for obstacle in problem.obstacles:
        ax.add_patch(Circle(obstacle.center, obstacle.radius, color="tab:red", alpha=0.25))
    ax.plot(0, 0, "ks", ms=6)
    bound = r_max * (1 + extra_margin)
    ax.set_xlim(-bound, bound)
    ax.set_ylim(-bound, bound)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)


def arm_points(arm, q) -> np.ndarray:
    l1 = arm.lengths[0]
    elbow = l1 * np.array([np.cos(q[0]), np.sin(q[0])])
    return np.array([[0.0, 0.0], elbow, arm.fk(q)])


def plot_workspace(plan: Plan, path: Path, snapshots: int = 6) -> Path:
    """End-effector path in the workspace, with the arm drawn at several instants."""
    problem = plan.problem
    traj = plan.trajectory
    t = traj.sample(10)
    q = traj.state(t)[:, :2]
    l1, l2 = problem.arm.lengths
    tip = np.stack([l1 * np.cos(q[:, 0]) + l2 * np.cos(q[:, 1]), l1 * np.sin(q[:, 0]) + l2 * np.sin(q[:, 1])], axis=1)
    fig = Figure(figsize=(6.5, 6.5))
    ax = fig.subplots()
    draw_workspace(ax, problem)
    for i, ti in enumerate(np.linspace(0, plan.duration, snapshots)):
        shade = 0.75 - 0.6 * i / max(1, snapshots - 1)
        points = arm_points(problem.arm, traj.state([ti])[0, :2])
        ax.plot(points[:, 0], points[:, 1], "-o", color=str(shade), lw=2.5, ms=4, zorder=2)
        ax.annotate(f"{ti:.2f} s", points[-1], textcoords="offset points", xytext=(4, 4), fontsize=7, color="0.3")
    ax.plot(tip[:, 0], tip[:, 1], color="tab:blue", lw=1.8, label="end-effector path", zorder=3)
    ax.plot(*tip[0], "o", color="tab:green", label="start", zorder=4)
    ax.plot(*tip[-1], "*", color="tab:red", ms=12, label="goal", zorder=4)
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title(f"{problem.name}: {plan.status}, T = {plan.duration:.3g} s, effort {plan.effort:.4g} N^2 m^2 s", fontsize=10)
    return _save(fig, path)


def plot_plan(plan: Plan, folder: Path) -> list[Path]:
    folder = Path(folder)
    return [plot_joints(plan, folder / "joints.png"), plot_workspace(plan, folder / "workspace.png")]
