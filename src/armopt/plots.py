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

COLOURS = tuple(f"tab:{c}" for c in ("blue", "orange", "green", "red", "purple", "brown", "pink", "gray", "olive", "cyan"))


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
    _holding_steps(axes[2], plan)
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


def _holding_steps(ax, plan: Plan):
    """Where an end has no hold, the arm at rest there needs its holding torque
    G(q), not the plan's end torque: draw the step, dotted, just outside the plan."""
    problem = plan.problem
    span = 0.06 * plan.duration
    label = "holding torque at rest (step: no hold)"
    for endpoint, index, side in ((problem.start, 0, -1.0), (problem.goal, -1, 1.0)):
        if endpoint.hold or np.any(endpoint.velocity):
            continue
        t_end = plan.t[index]
        held = problem.arm.gravity_torques(plan.q[index])
        for i in range(2):
            ax.plot([t_end, t_end, t_end + side * span], [plan.tau[index, i], held[i], held[i]], ":", color=COLOURS[i], lw=1.2,
                    label=label)
            label = None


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
    tip = problem.arm.fk_many(q)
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


def draw_alternatives(plan: Plan, axes=None, count: int = 4, snapshots: int = 5) -> Figure:
    """The best ``count`` distinct optima of the global search side by side:
    each one's end-effector path, the arm at a few instants, its class,
    duration and cost (the chosen plan first). Draws into ``axes`` (a sequence
    of at least ``count`` axes) if given; returns the figure."""
    problem = plan.problem
    optima = [o for o in (plan.search.optima if plan.search is not None else []) if getattr(o, "trajectory", None) is not None][:count]
    if axes is None:
        fig = Figure(figsize=(3.4 * max(1, len(optima)), 3.8))
        axes = np.atleast_1d(fig.subplots(1, max(1, len(optima))))
    fig = axes[0].figure
    best = optima[0].cost if optima else np.nan
    for ax, optimum in zip(axes, optima):
        traj = optimum.trajectory
        q = traj.state(traj.sample(10))[:, :2]
        tip = problem.arm.fk_many(q)
        draw_workspace(ax, problem)
        for i, ti in enumerate(np.linspace(0, traj.duration, snapshots)):
            shade = 0.8 - 0.6 * i / max(1, snapshots - 1)
            points = arm_points(problem.arm, traj.state([ti])[0, :2])
            ax.plot(points[:, 0], points[:, 1], "-o", color=str(shade), lw=2, ms=3, zorder=2)
        ax.plot(tip[:, 0], tip[:, 1], color="tab:blue" if optimum is optima[0] else "tab:orange", lw=1.6, zorder=3)
        ax.plot(*tip[0], "o", color="tab:green", zorder=4)
        ax.plot(*tip[-1], "*", color="tab:red", ms=10, zorder=4)
        a, b = optimum.winding
        extra = "  (chosen)" if optimum is optima[0] else f"  (+{(optimum.cost / best - 1) * 100:.0f}%)"
        ax.set_title(f"class {a:+d},{b:+d}, T = {optimum.duration:.2f} s\ncost {optimum.cost:.4g}{extra}", fontsize=9)
        ax.tick_params(labelsize=7)
    if not optima:
        axes[0].text(0.5, 0.5, "no distinct optima", ha="center", va="center", transform=axes[0].transAxes)
    fig.suptitle(f"{problem.name}: the best distinct optima of the global search", fontsize=10)
    return fig


def plot_plan(plan: Plan, folder: Path) -> list[Path]:
    folder = Path(folder)
    paths = [plot_joints(plan, folder / "joints.png"), plot_workspace(plan, folder / "workspace.png")]
    if plan.search is not None and len([o for o in plan.search.optima if getattr(o, "trajectory", None) is not None]) > 1:
        paths.append(_save(draw_alternatives(plan), folder / "alternatives.png"))
    return paths


def plot_tracking(plan: Plan, results, folder: Path) -> list[Path]:
    """Desired and actual end-effector paths, error and torques against time, per controller."""
    folder = Path(folder)
    problem = plan.problem
    fig = Figure(figsize=(6.5, 6.5))
    ax = fig.subplots()
    draw_workspace(ax, problem)
    desired = results[0].desired_xy
    ax.plot(desired[:, 0], desired[:, 1], color="k", lw=3, alpha=0.25, label="plan")
    for i, r in enumerate(results):
        ok = np.isfinite(r.actual_xy).all(axis=1)
        ax.plot(r.actual_xy[ok, 0], r.actual_xy[ok, 1], color=COLOURS[i % len(COLOURS)], lw=1.2, label=f"{r.label}: rms {r.rms_error_m * 1e3:.3g} mm")
    ax.legend(loc="lower left", fontsize=7)
    ax.set_title(f"{problem.name}: end-effector paths in closed loop", fontsize=10)
    paths = [_save(fig, folder / "tracking_paths.png")]

    fig = Figure(figsize=(7.5, 6.5))
    axes = fig.subplots(2, 1, sharex=True)
    for i, r in enumerate(results):
        colour = COLOURS[i % len(COLOURS)]
        t = r.run.t[1:]
        error = np.hypot(*(r.actual_xy - r.desired_xy).T)
        axes[0].semilogy(t, np.maximum(error * 1e3, 1e-6), color=colour, lw=1, label=r.label)
        axes[1].plot(r.run.t[:-1], r.run.tau[:, 0], color=colour, lw=1)
        axes[1].plot(r.run.t[:-1], r.run.tau[:, 1], color=colour, lw=1, ls="--")
    for ax in axes:
        ax.axvline(plan.duration, color="0.5", lw=0.8, ls=":")
        ax.grid(alpha=0.3)
    _limit_lines(axes[1], problem.limits.torque)
    spec = problem.tracking
    if spec and spec.disturbance:
        for ax in axes:
            ax.axvspan(spec.disturbance.start, spec.disturbance.start + spec.disturbance.duration, color="tab:red", alpha=0.15)
    axes[0].set_ylabel("end-effector error [mm]")
    axes[0].legend(fontsize=7)
    axes[1].set_ylabel(f"motor torque [N m]\n(solid: 1, dashed: 2; {problem.arm.actuation})")
    axes[1].set_xlabel("time [s] (dotted: end of plan)")
    paths.append(_save(fig, folder / "tracking_error.png"))
    return paths


def animate(plan: Plan, path: Path, results=None, frames: int = 60) -> Path:
    """A GIF of the arm following the plan: the planned arm faint, the simulated one
    (of the first controller, if given) solid."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    problem = plan.problem
    fig = Figure(figsize=(5, 5))
    ax = fig.subplots()
    draw_workspace(ax, problem)
    end = plan.duration if not results else results[0].run.t[-1]
    times = np.linspace(0, end, frames)
    (planned,) = ax.plot([], [], "-o", color="0.6", alpha=0.5, lw=4, ms=5, label="plan")
    (actual,) = ax.plot([], [], "-o", color="tab:blue", lw=2, ms=4, label=results[0].label if results else None)
    (trace,) = ax.plot([], [], color="tab:blue", lw=0.8)
    title = ax.set_title("")
    ax.legend(loc="lower left", fontsize=7)
    trail = []

    def update(i):
        t = times[i]
        q_plan = plan.trajectory.state([min(t, plan.duration)])[0, :2]
        pts = arm_points(problem.arm, q_plan)
        planned.set_data(pts[:, 0], pts[:, 1])
        if results:
            run = results[0].run
            k = min(int(round(t / (run.t[1] - run.t[0]))), len(run.x) - 1)
            pts = arm_points(problem.arm, run.x[k, :2])
        actual.set_data(pts[:, 0], pts[:, 1])
        trail.append(pts[-1])
        trace.set_data(*np.array(trail).T)
        title.set_text(f"{problem.name}: t = {t:.2f} s")
        return planned, actual, trace, title

    animation = FuncAnimation(fig, update, frames=frames, blit=False)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    animation.save(path, writer=PillowWriter(fps=20), dpi=70)
    return path


def _read_batch(folder: Path):
    import csv

    with (Path(folder) / "batch.csv").open() as stream:
        return list(csv.DictReader(stream))


def _float(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("nan")


def plot_batch(folder: Path) -> list[Path]:
    """Views of a sweep, from ``batch.csv``: an effort map over the workspace for a
    grid of goals (per elbow branch and the better of the two), and the
    effort-duration curve for a sweep of durations."""
    folder = Path(folder)
    rows = _read_batch(folder)
    if not rows:
        return []
    import json

    try:
        swept = set(json.loads((folder / "batch.json").read_text()).get("swept", []))
    except (OSError, ValueError):
        swept = set(rows[0].keys())
    paths = []
    if {"goal.xy[0]", "goal.xy[1]"} <= swept:
        paths.append(_effort_map(folder, rows))
    if "duration" in swept:
        paths.append(_effort_duration(folder, rows))
    return paths


def _effort_map(folder, rows) -> Path:
    rows = [r for r in rows if np.isfinite(_float(r.get("goal.xy[0]"))) and np.isfinite(_float(r.get("goal.xy[1]")))]
    elbows = sorted({r.get("goal.elbow") or "positive" for r in rows})
    xs = sorted({_float(r["goal.xy[0]"]) for r in rows})
    ys = sorted({_float(r["goal.xy[1]"]) for r in rows})
    grids = {}
    for elbow in elbows:
        grid = np.full((len(ys), len(xs)), np.nan)
        for r in rows:
            if (r.get("goal.elbow") or "positive") != elbow or r.get("success") != "True":
                continue
            grid[ys.index(_float(r["goal.xy[1]"])), xs.index(_float(r["goal.xy[0]"]))] = _float(r["effort"])
        grids[elbow] = grid
    panels = list(grids.items())
    if len(grids) > 1:
        with np.errstate(invalid="ignore"):
            panels.append(("better of the two", np.fmin(*grids.values())))
    finite = np.concatenate([g[np.isfinite(g)] for _, g in panels]) if panels else np.array([1.0])
    low, high = (np.percentile(finite, 2), np.percentile(finite, 98)) if finite.size else (0, 1)
    fig = Figure(figsize=(5.0 * len(panels) + 1.0, 5.0), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    # The arm of a solved problem, for the reachable annulus and the start point.
    first = next((r for r in rows if r.get("success") == "True"), None)
    summary = None
    if first is not None:
        import json

        summary = json.loads((folder / first["name"] / "summary.json").read_text())
    dx = (xs[1] - xs[0]) if len(xs) > 1 else 0.1
    dy = (ys[1] - ys[0]) if len(ys) > 1 else 0.1
    extent = (xs[0] - dx / 2, xs[-1] + dx / 2, ys[0] - dy / 2, ys[-1] + dy / 2)
    image = None
    for ax, (title, grid) in zip(axes, panels):
        image = ax.imshow(grid, origin="lower", extent=extent, cmap="viridis", vmin=low, vmax=high, interpolation="nearest")
        ax.set_title(f"goal elbow: {title}" if title in ("positive", "negative") else title, fontsize=10)
        ax.set_xlabel("goal x [m]")
        ax.set_ylabel("goal y [m]")
        ax.set_aspect("equal")
        ax.plot(0, 0, "ks", ms=5)
        if summary is not None and summary.get("arm"):
            l1, l2 = summary["arm"]["lengths"]
            for radius in {abs(l1 - l2), l1 + l2} - {0.0}:
                ax.add_patch(Circle((0, 0), radius, fill=False, color="w", lw=0.8, ls="--"))
            ax.plot(*summary["start_xy"], "o", color="tab:red", ms=7, label="start")
            ax.legend(loc="lower left", fontsize=7)
    fig.colorbar(image, ax=list(axes), label="minimum effort  [N^2 m^2 s]", shrink=0.8)
    fig.suptitle(f"Minimum effort to reach each goal ({len(rows)} problems; blank: unreachable or not converged)", fontsize=10)
    return _save(fig, folder / "effort_map.png")


def _effort_duration(folder, rows) -> Path:
    rows = [r for r in rows if np.isfinite(_float(r.get("duration")))]
    groups = {}
    for r in rows:
        if r.get("success") != "True":
            continue
        key = r.get("goal.elbow", "")
        groups.setdefault(key, []).append((_float(r["duration"]), _float(r["effort"])))
    fig = Figure(figsize=(6.5, 4.5))
    ax = fig.subplots()
    for i, (key, points) in enumerate(sorted(groups.items())):
        points.sort()
        d, e = np.array(points).T
        ax.plot(d, e, "o-", color=COLOURS[i % len(COLOURS)], label=str(key) if key else None)
    ax.set_xlabel("duration [s]")
    ax.set_ylabel("effort  [N^2 m^2 s]")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    if any(groups):
        ax.legend(fontsize=8)
    ax.set_title("Effort against duration", fontsize=10)
    return _save(fig, folder / "effort_duration.png")
