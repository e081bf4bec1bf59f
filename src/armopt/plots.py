"""Figures. They read plans and tracking results and never solve anything.

Each ``plot_*`` function draws into the axes it is given (``ax=`` or ``axes=``;
new ones in a new figure when not) and returns the figure; saving, naming and
dpi are the caller's (:func:`save`, :func:`plot_plan`, :func:`plot_tracking`).
Built on matplotlib's object-oriented API (``Figure``), so no display or
backend choice is needed.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Patch

from . import plotgeometry
from .audit import torque_rates
from .plan import Plan

COLOURS = tuple(f"tab:{c}" for c in ("blue", "orange", "green", "red", "purple", "brown", "pink", "gray", "olive", "cyan"))
JOINT_STYLES = ("--", ":")


def save(fig: Figure, path: Path, dpi: int = 110) -> Path:
    """Write ``fig`` to ``path`` through a temporary name (never a half-written PNG)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.stem}.tmp{path.suffix}")
    fig.savefig(temporary, dpi=dpi, bbox_inches="tight")
    temporary.replace(path)
    return path


_save = save


def _figures(value: float, digits: int = 4) -> str:
    """``value`` to ``digits`` significant figures, trailing zeros kept (110.99 ->
    ``111.0``, beside ``105.1``), whole numbers from 10**digits up (1040, not 1.04e+03)."""
    if not math.isfinite(value):
        return str(value)
    if abs(float(f"{value:.{digits}g}")) >= 10**digits:  # 999.6 to 3 figures is 1000: no exponent
        return f"{value:.0f}"
    return f"{value:#.{digits}g}".rstrip(".")


def _axes(ax, rows: int = 1, cols: int = 1, figsize=(6.5, 6.5), **options):
    """``(figure, axes)``: the given axes and their figure, or new ones."""
    if ax is not None:
        axes = np.atleast_1d(ax)
        return axes.flat[0].figure, (axes if axes.size > 1 else axes.flat[0])
    fig = Figure(figsize=figsize, **options)
    return fig, fig.subplots(rows, cols, **({"sharex": True} if rows > 1 and cols == 1 else {}))


def _limit_lines(ax, limit, unit: str, what: str, colour="0.35"):
    """Dashed (joint 1) and dotted (joint 2) lines at +-limit, labelled in the legend."""
    if limit is None:
        return
    values = np.atleast_1d(limit)
    same = len(values) == 2 and values[0] == values[1]
    for i, value in enumerate(values[:1] if same else values):
        label = f"{what} limit ±{value:g} {unit}" + ("" if same else f" (joint {i + 1})")
        ax.axhline(value, color=colour, lw=0.9, ls=JOINT_STYLES[i], label=label)
        ax.axhline(-value, color=colour, lw=0.9, ls=JOINT_STYLES[i])


def plot_joints(plan: Plan, axes=None) -> Figure:
    """Joint angles, velocities and motor torques against time (and, with
    ``limits.torque_rate``, the torques' rates); limits as labelled lines."""
    limits = plan.problem.limits
    rows = 4 if limits.torque_rate is not None else 3
    fig, axes = _axes(axes, rows, 1, figsize=(8.5, 7.5 if rows == 3 else 9.5), layout="constrained")
    traj = plan.trajectory
    t = traj.sample(10)
    x, tau = traj.state(t), traj.torque(t)
    for i in range(2):
        axes[0].plot(t, x[:, i], color=COLOURS[i], label=f"q{i + 1}")
        axes[0].plot(plan.t, plan.q[:, i], ".", color=COLOURS[i], ms=3)
        axes[1].plot(t, x[:, 2 + i], color=COLOURS[i], label=f"qd{i + 1}")
        axes[2].plot(t, tau[:, i], color=COLOURS[i], label=f"tau{i + 1}")
        axes[2].plot(plan.t, plan.tau[:, i], ".", color=COLOURS[i], ms=3)
    _holding_steps(axes[2], plan)
    for mark in phase_marks(plan):  # when each via point or goal was reached, and the rests
        if mark["time_s"] is None:
            continue
        for ax in axes:
            ax.axvline(mark["time_s"], color="tab:purple" if mark["kind"] == "via" else "tab:red", lw=0.8, ls="-.")
            if mark["dwell_s"]:
                ax.axvspan(mark["time_s"], mark["time_s"] + mark["dwell_s"], color="0.85", zorder=0)
        late = mark["time_s"] > 0.9 * plan.duration  # at the right edge: the label to the line's left, clear of the legend
        axes[0].annotate(mark["label"], (mark["time_s"], 1.0), xycoords=("data", "axes fraction"), xytext=(-2 if late else 2, -10),
                         textcoords="offset points", fontsize=7, color="0.3", ha="right" if late else "left")
    _limit_lines(axes[1], limits.velocity, "rad/s", "velocity")
    _limit_lines(axes[2], limits.torque, "N m", "torque")
    if limits.elbow is not None:
        axes[0].plot(t, x[:, 1] - x[:, 0], color="0.5", lw=0.8, label="elbow q2 - q1")
        low, high = limits.elbow
        axes[0].axhline(low, color="0.35", lw=0.9, ls="--", label=f"elbow limits [{low:g}, {high:g}] rad")
        axes[0].axhline(high, color="0.35", lw=0.9, ls="--")
    if limits.angles is not None:
        shared = {v for v in (limits.angles[0][0], limits.angles[0][1]) if v in limits.angles[1]}
        for i, (low, high) in enumerate(limits.angles):
            label = f"q{i + 1} range [{low:g}, {high:g}] rad"
            for value in (low, high):
                if value in shared:
                    continue  # both joints' bound: one line, below
                axes[0].axhline(value, color=COLOURS[i], lw=0.9, ls=JOINT_STYLES[i], alpha=0.7, label=label)
                label = None
            if label is not None:  # both its bounds shared: in the legend all the same
                axes[0].plot([], [], color=COLOURS[i], lw=0.9, ls=JOINT_STYLES[i], label=label)
        for value in sorted(shared):  # one line where the two joints' bounds coincide (drawn twice, they mixed)
            axes[0].axhline(value, color="0.3", lw=0.9, ls="-.", alpha=0.8, label=f"q1 and q2 bound {value:g} rad")
    if rows == 4:
        # each interval's own polynomial at both its ends: a rate is not continuous at the nodes
        s_points = np.linspace(0.0, 1.0, 11)
        breaks = traj.torque_poly.breaks
        times = (breaks[:-1, None] + np.diff(breaks)[:, None] * s_points[None, :]).T.ravel()
        rates = torque_rates(traj, 10)
        order = np.argsort(times, kind="stable")
        for i in range(2):
            axes[3].plot(times[order], rates[order, i], color=COLOURS[i], label=f"d tau{i + 1} / dt")
        _limit_lines(axes[3], limits.torque_rate, "N m/s", "torque rate")
        axes[3].set_ylabel("motor torque rate [N m/s]")
    actuation = plan.problem.arm.actuation
    axes[0].set_ylabel("absolute angle [rad]")
    axes[1].set_ylabel("angular velocity [rad/s]")
    axes[2].set_ylabel(f"motor torque [N m]\n({actuation} actuation)")
    axes[-1].set_xlabel("time [s]   (dots: mesh nodes)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0)
    fig.suptitle(
        f"{plan.problem.name}: {plan.status}, cost {plan.cost:.4g}, T = {plan.duration:.3g} s "
        f"({plan.method}, N = {plan.intervals})",
        fontsize=10,
    )
    return fig


def _holding_steps(ax, plan: Plan):
    """Where an end has no hold, the arm at rest there needs its holding torque
    G(q), not the plan's end torque: draw the step, dotted, just outside the plan."""
    problem = plan.problem
    span = 0.06 * plan.duration
    label = "torque holding the arm at rest\n(no hold asked: a step to it)"
    for endpoint, index, side in ((problem.start, 0, -1.0), (problem.goal, -1, 1.0)):
        if endpoint.hold or np.any(endpoint.velocity):
            continue
        t_end = plan.t[index]
        held = problem.arm.gravity_torques(plan.q[index])
        for i in range(2):
            ax.plot([t_end, t_end, t_end + side * span], [plan.tau[index, i], held[i], held[i]], ":", color=COLOURS[i], lw=1.2,
                    label=label)
            label = None


#: a light box under the labels drawn over the arm (the links may pass behind them)
LABEL_BOX = {"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.75}


def phase_marks(plan: Plan) -> list[dict]:
    """The via points, or the goals of a sequence before the last, to mark: each
    with ``label``, ``xy`` [m], ``kind`` (``via`` or ``goal``), and where the plan
    says so, ``time_s`` (when it was passed) and ``dwell_s``."""
    problem = plan.problem
    passed = (plan.phases or {}).get("via") or (plan.phases or {}).get("goals") or []
    segments = (plan.phases or {}).get("segments") or []
    marks = []
    if problem.via:
        for i, via in enumerate(problem.via):
            marks.append({"label": f"via {i + 1}", "xy": via.xy, "kind": "via",
                          "time_s": passed[i]["time_s"] if i < len(passed) else None, "dwell_s": 0.0})
    else:
        for i, stop in enumerate(problem.goals):
            marks.append({"label": f"goal {i + 1}", "xy": stop.endpoint.xy, "kind": "goal",
                          "time_s": segments[i]["arrive_s"] if i < len(segments) else None, "dwell_s": stop.dwell})
    return marks


def draw_phase_marks(ax, plan: Plan, labels: bool = True):
    """Mark the via points (diamonds) and the goals of a sequence (numbered), with the time each was reached."""
    marks = phase_marks(plan)
    for i, mark in enumerate(marks):
        colour = "tab:purple" if mark["kind"] == "via" else "tab:red"
        symbol = "D" if mark["kind"] == "via" else "*"
        legend = ("via point" if mark["kind"] == "via" else "goals of the sequence") if i == 0 else None
        ax.plot(*mark["xy"], symbol, color=colour, mfc="none" if mark["kind"] == "via" else colour, mew=2,
                ms=10 if mark["kind"] == "via" else 13, label=legend, zorder=6)
        if labels:
            text = mark["label"]
            if mark["time_s"] is not None:
                text += f" at {mark['time_s']:.2f} s"
            if mark["dwell_s"]:
                text += f", rests {mark['dwell_s']:g} s"
            # Outward from the base, as the snapshots' times, on a light box: the arm may pass behind.
            direction = np.asarray(mark["xy"], dtype=float) / max(float(np.hypot(*mark["xy"])), 1e-9)
            ha = "left" if direction[0] >= 0 else "right"
            if _runs_out(ax, mark["xy"][0], text, 7.5, ha):
                ha, direction = "center", np.array([0.0, 1.0 if direction[1] >= 0 else -1.0])  # above or below instead
            ax.annotate(text, mark["xy"], textcoords="offset points", xytext=tuple(11 * direction), fontsize=7.5, color=colour, zorder=7,
                        ha=ha, va="bottom" if direction[1] >= 0 else "top", bbox=LABEL_BOX)


def _runs_out(ax, x: float, text: str, fontsize: float, ha: str) -> bool:
    """Whether ``text`` set at data ``x`` to the ``ha`` side would pass the axes'
    left or right edge: its width estimated at 0.55 em a character, the axes'
    width from its position in the figure (no drawing needed)."""
    low, high = ax.get_xlim()
    width_in = ax.get_position().width * ax.figure.get_figwidth()
    if width_in <= 0 or high <= low:
        return False
    length = 0.55 * fontsize / 72 * len(text) * (high - low) / width_in + 0.02 * (high - low)  # [data], with the offset and box
    return x - length < low if ha == "right" else x + length > high


def draw_workspace(ax, problem, extra_margin: float = 0.1):
    """The reachable annulus, the base and the obstacles, with equal axes."""
    r_min, r_max = problem.arm.reach
    ax.add_patch(Circle((0, 0), r_max, fill=False, color="0.6", lw=0.8, ls="--"))
    if r_min > 0:
        ax.add_patch(Circle((0, 0), r_min, fill=False, color="0.6", lw=0.8, ls="--"))
    bound = r_max * (1 + extra_margin)
    plotgeometry.draw_obstacles(ax, problem, bound)
    ax.plot(0, 0, "ks", ms=6)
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


def requested_point(problem, which: str) -> np.ndarray:
    """The start or goal as the problem asks for it [m] (not where a plan ended)."""
    endpoint = getattr(problem, which)
    return np.array(endpoint.xy) if endpoint.xy is not None else problem.arm.fk(endpoint.q)


def _time_labels(ax, tips, times, spacing: float, taken=()):
    """Label the snapshots' tips with their time, outward from the base, skipping any
    that would sit within ``spacing`` [m] of a label already drawn or of the
    points of ``taken`` (labelled already: the goals of a sequence)."""
    placed = [np.asarray(p, dtype=float) for p in taken]
    for tip, ti in zip(tips, times):
        if any(np.hypot(*(tip - p)) < spacing for p in placed):
            continue
        placed.append(tip)
        direction = tip / max(np.hypot(*tip), 1e-9)
        low, high = ax.get_xlim()
        if min(tip[0] - low, high - tip[0]) < 0.2 * (high - low):
            # Near the left or right edge an outward label would leave the axes: above or below the tip.
            offset, ha = (0, 10 if direction[1] >= 0 else -10), "center"
        else:
            offset, ha = tuple(12 * direction), "left" if direction[0] >= 0 else "right"
        ax.annotate(f"{ti:.2f} s", tip, textcoords="offset points", xytext=offset, fontsize=7, color="0.25",
                    ha=ha, va="bottom" if direction[1] >= 0 else "top", bbox=LABEL_BOX, zorder=5)


def plot_workspace(plan: Plan, ax=None, snapshots: int = 6) -> Figure:
    """End-effector path in the workspace, the arm at several instants, the start and
    the requested goal (and where the plan ended, if that is elsewhere)."""
    fig, ax = _axes(ax)
    problem = plan.problem
    traj = plan.trajectory
    q = traj.state(traj.sample(10))[:, :2]
    tip = problem.arm.fk_many(q)
    draw_workspace(ax, problem)
    times = np.linspace(0, plan.duration, snapshots)
    tips = []
    for i, ti in enumerate(times):
        shade = 0.75 - 0.6 * i / max(1, snapshots - 1)
        points = arm_points(problem.arm, traj.state([ti])[0, :2])
        plotgeometry.draw_capsules(ax, problem, traj.state([ti])[0, :2], colour=str(shade))
        ax.plot(points[:, 0], points[:, 1], "-o", color=str(shade), lw=2.5, ms=4, zorder=2)
        tips.append(points[-1])
    mass, inertia = problem.arm.payload
    if mass > 0 or inertia > 0:  # the load held at the tip, at each instant drawn
        tips_array = np.array(tips)
        label = f"payload {mass:g} kg" + (f", {inertia:g} kg m^2" if inertia > 0 else "")
        ax.plot(tips_array[:, 0], tips_array[:, 1], "o", ms=9, mfc="0.45", mec="k", zorder=3.5, label=label)
    _time_labels(ax, tips, times, spacing=0.12 * sum(problem.arm.lengths), taken=[m["xy"] for m in phase_marks(plan)])
    ax.plot(tip[:, 0], tip[:, 1], color="tab:blue", lw=1.8, label="end-effector path", zorder=3)
    start, goal = requested_point(problem, "start"), requested_point(problem, "goal")
    # Above the goals' stars: a cycle's last goal is its start.
    ax.plot(*start, "o", color="tab:green", ms=7, label="start", zorder=6.5)
    if not problem.goals:
        ax.plot(*goal, "*", color="tab:red", ms=14, label="goal (requested)", zorder=5)
    draw_phase_marks(ax, plan)
    miss = np.hypot(*(tip[-1] - goal))
    if miss > 1e-3 * sum(problem.arm.lengths):
        ax.plot(*tip[-1], "x", color="k", ms=9, mew=2, label=f"plan's end, {miss:.3g} m from the goal", zorder=6)
    plotgeometry.mark_contacts(ax, problem, traj.state(traj.sample(40))[:, :2])
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title(f"{problem.name}: {plan.status}, T = {plan.duration:.3g} s, effort {plan.effort:.4g} N^2 m^2 s", fontsize=10)
    return fig


def alternatives_shown(optima: list, count: int) -> list:
    """Which of ``optima`` (best first) ``alternatives.png`` draws: the first, then the
    cheapest of each other class, then the next cheapest, ``count`` in all, in
    the order of ``optima``."""
    chosen, classes = [], set()
    for o in optima:  # the best of each class
        if len(chosen) < count and tuple(o.winding) not in classes:
            chosen.append(o)
            classes.add(tuple(o.winding))
    for o in optima:  # then the rest, cheapest first
        if len(chosen) < count and not any(o is c for c in chosen):
            chosen.append(o)
    return [o for o in optima if any(o is c for c in chosen)]


def draw_alternatives(plan: Plan, axes=None, count: int = 4, snapshots: int = 5) -> Figure:
    """The best ``count`` distinct optima of the global search side by side:
    each one's end-effector path, the arm at a few instants, its class,
    duration and cost (the chosen plan first, then by cost). The cheapest of each
    class come before a second optimum of a class already shown, whose motion
    is often nearly the same (:func:`alternatives_shown`). Draws into ``axes``
    (a sequence of at least ``count`` axes) if given; returns the figure."""
    problem = plan.problem
    optima = alternatives_shown([o for o in (plan.search.optima if plan.search is not None else [])
                                 if getattr(o, "trajectory", None) is not None], count)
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
        twin = optimum.mirror_class
        mirrored = f"; mirror {twin[0]:+d},{twin[1]:+d}" if twin is not None else ""
        ax.set_title(f"class {a:+d},{b:+d}, T = {optimum.duration:.2f} s\ncost {_figures(optimum.cost)}{extra}{mirrored}", fontsize=9)
        ax.tick_params(labelsize=7)
        if ax is not axes[0]:
            ax.set_ylabel("")
    if not optima:
        axes[0].text(0.5, 0.5, "no distinct optima", ha="center", va="center", transform=axes[0].transAxes)
    fig.suptitle(f"{problem.name}: the best distinct optima of the global search", fontsize=10)
    fig.text(0.5, 0.005, "end-effector path from the start (green) to the goal (red star); the arm drawn light (start) to dark (end); "
             "class: whole turns of q1, q2 beyond the nearest class"
             + ("; mirror: its mirror image's class (the same cost)" if plan.search is not None and plan.search.mirrored else ""),
             ha="center", fontsize=7, color="0.3")
    return fig


def plot_plan(plan: Plan, folder: Path) -> list[Path]:
    """Draw and save ``joints.png``, ``workspace.png`` and, after a global search with
    several distinct optima, ``alternatives.png`` into ``folder``."""
    folder = Path(folder)
    paths = [save(plot_joints(plan), folder / "joints.png"), save(plot_workspace(plan), folder / "workspace.png")]
    if plan.search is not None and len([o for o in plan.search.optima if getattr(o, "trajectory", None) is not None]) > 1:
        paths.append(save(draw_alternatives(plan), folder / "alternatives.png"))
    return paths


# ---------------------------------------------------------------------- tracking
def _magnification(results, reach: float) -> float:
    """A round factor that shows the median controller's largest error as about 8% of
    the reach (a controller far worse than the others would hide the rest)."""
    errors = [r.max_error_m for r in results if math.isfinite(r.max_error_m) and r.max_error_m > 0]
    if not errors:
        return 1.0
    factor = 0.08 * reach / float(np.median(errors))
    if factor <= 1:
        return 1.0
    exponent = math.floor(math.log10(factor))
    mantissa = max(m for m in (1, 2, 5) if m * 10**exponent <= factor)
    return float(mantissa * 10**exponent)


def plot_tracking_paths(plan: Plan, results, axes=None) -> Figure:
    """Left: the paths at workspace scale. Right: each controller's deviation from the
    plan magnified (plan point + M x error), so that millimetre errors show; a
    controller whose magnified error would leave the workspace is left out there.
    Where no magnification helps (the median controller's error is already large)
    the right panel would repeat the left: one panel (given two axes, the second
    says so). The legends sit below the panels, off the paths."""
    problem = plan.problem
    reach = sum(problem.arm.lengths)
    scale = _magnification(results, reach)
    fig, axes = _axes(axes, 1, 2 if scale > 1 else 1, figsize=(12.0, 6.6) if scale > 1 else (6.5, 7.0), layout="constrained")
    axes = list(np.atleast_1d(axes))
    if scale <= 1 and len(axes) > 1:
        for spare in axes[1:]:
            spare.set_axis_off()
            spare.text(0.5, 0.5, "errors already at workspace scale:\nsee the paths on the left", ha="center", va="center",
                       transform=spare.transAxes, fontsize=9, color="0.3")
        axes = axes[:1]
    desired = results[0].desired_xy
    for ax, magnified in zip(axes, (False, True)):
        draw_workspace(ax, problem)
        ax.plot(desired[:, 0], desired[:, 1], color="k", lw=1.0, ls="--", label="plan", zorder=5)
        for i, r in enumerate(results):
            colour = COLOURS[i % len(COLOURS)]
            ok = np.isfinite(r.actual_xy).all(axis=1)
            if magnified:
                if not math.isfinite(r.max_error_m) or scale * r.max_error_m > 0.3 * reach:
                    ax.plot([], [], color=colour, lw=1.4, label=f"{r.label}: not shown, max {_figures(r.max_error_m * 1e3, 3)} mm is too large at x{scale:g}")
                    continue
                shown = r.desired_xy + scale * (r.actual_xy - r.desired_xy)
                label = f"{r.label}: max {_figures(r.max_error_m * 1e3, 3)} mm"
            else:
                shown, label = r.actual_xy, f"{r.label}: rms {_figures(r.rms_error_m * 1e3, 3)} mm"
            ax.plot(shown[ok, 0], shown[ok, 1], color=colour, lw=1.4, alpha=0.85, label=label)
        ax.plot(*requested_point(problem, "goal"), "*", color="tab:red", ms=12, zorder=6)
    for ax in axes:  # below the panel, in the controllers' order: nothing covers a path
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.08), fontsize=7, frameon=False)
    axes[0].set_title(f"{problem.name}: end-effector paths in closed loop (to scale)", fontsize=10)
    if len(axes) > 1:
        axes[1].set_title(f"errors magnified x{scale:g}: plan + {scale:g} x (actual - plan)", fontsize=10)
    return fig


def _smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Moving mean over ``window`` samples (same length; the ends use what they have)."""
    if window <= 1:
        return values
    kernel = np.ones(window)
    total = np.apply_along_axis(lambda v: np.convolve(v, kernel, mode="same"), 0, values)
    count = np.convolve(np.ones(len(values)), kernel, mode="same")[:, None]
    return total / count


def plot_tracking_error(plan: Plan, results, axes=None) -> Figure:
    """End-effector error (log scale) and each joint's motor torque in a panel of its
    own, against time; with measurement noise the torques are shown as a 20 ms mean."""
    fig, axes = _axes(axes, 3, 1, figsize=(9.5, 8.5), layout="constrained")
    problem = plan.problem
    spec = problem.tracking
    noisy = bool(spec and spec.noise > 0)
    for i, r in enumerate(results):
        colour = COLOURS[i % len(COLOURS)]
        t = r.run.t[1:]
        error = np.hypot(*(r.actual_xy - r.desired_xy).T)
        axes[0].semilogy(t, np.maximum(error * 1e3, 1e-6), color=colour, lw=1, label=r.label)
        dt = r.run.t[1] - r.run.t[0]
        tau = _smooth(r.run.tau, int(round(0.02 / dt)) if noisy else 1)
        for joint in range(2):
            axes[1 + joint].plot(r.run.t[:-1], tau[:, joint], color=colour, lw=1)
    planned_t = plan.trajectory.sample(10)
    planned_tau = plan.trajectory.torque(planned_t)
    for joint in range(2):
        ax = axes[1 + joint]
        ax.plot(planned_t, planned_tau[:, joint], color="k", lw=1.0, ls="--", label="plan")
        limit = problem.limits.torque
        if limit is not None:
            ax.axhline(limit[joint], color="0.35", lw=0.9, ls=":", label=f"limit ±{limit[joint]:g} N m")
            ax.axhline(-limit[joint], color="0.35", lw=0.9, ls=":")
        ax.set_ylabel(f"motor {joint + 1} torque [N m]" + ("\n(20 ms mean)" if noisy else ""))
        ax.legend(loc="upper right", fontsize=7)
    from .tracking import SETTLE_TOLERANCE

    axes[0].axhline(SETTLE_TOLERANCE * 1e3, color="0.5", lw=0.8, ls="-.", label=f"settle tolerance {SETTLE_TOLERANCE * 1e3:g} mm")
    for ax in axes:
        ax.axvline(plan.duration, color="0.5", lw=0.8, ls=":")
        ax.grid(alpha=0.3)
    if spec and spec.disturbance:
        for ax in axes:
            ax.axvspan(spec.disturbance.start, spec.disturbance.start + spec.disturbance.duration, color="tab:red",
                       alpha=0.15, label="push" if ax is axes[0] else None)
    axes[0].set_ylabel("end-effector error [mm]")
    axes[0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    axes[2].set_xlabel(f"time [s]   (dotted: end of the plan; {problem.arm.actuation} actuation)")
    fig.suptitle(f"{problem.name}: tracking error and motor torques", fontsize=10)
    return fig


def plot_tracking(plan: Plan, results, folder: Path) -> list[Path]:
    """Draw and save ``tracking_paths.png`` and ``tracking_error.png`` into ``folder``."""
    folder = Path(folder)
    return [
        save(plot_tracking_paths(plan, results), folder / "tracking_paths.png"),
        save(plot_tracking_error(plan, results), folder / "tracking_error.png"),
    ]


def animate(plan: Plan, path: Path, results=None, fps: int = 20, progress: bool = False) -> Path:
    """A GIF of the arm at real speed (``fps`` frames per simulated second): the tracked
    arm (first controller, if given) solid, the plan's arm dashed on top of it."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    problem = plan.problem
    fig = Figure(figsize=(5, 5))
    ax = fig.subplots()
    draw_workspace(ax, problem)
    end = plan.duration if not results else results[0].run.t[-1]
    frames = max(2, int(math.ceil(end * fps)) + 1)
    times = np.linspace(0, end, frames)
    (actual,) = ax.plot([], [], "-o", color="tab:blue", lw=3.5, ms=6, label=results[0].label if results else "plan")
    (planned,) = ax.plot([], [], "o--", color="k", lw=1.2, ms=3, label="plan" if results else None, zorder=5)
    (trace,) = ax.plot([], [], color="tab:blue", lw=0.8)
    if not problem.goals:
        ax.plot(*requested_point(problem, "goal"), "*", color="tab:red", ms=12, label="goal")
    draw_phase_marks(ax, plan)
    title = ax.set_title("")
    ax.legend(loc="lower left", fontsize=7)
    capsules = plotgeometry.capsule_updater(ax, problem)
    trail = []

    def update(i):
        t = times[i]
        q_plan = plan.trajectory.state([min(t, plan.duration)])[0, :2]
        plan_points = arm_points(problem.arm, q_plan)
        points = plan_points
        capsules(q_plan)
        if results:
            run = results[0].run
            k = min(int(round(t / (run.t[1] - run.t[0]))), len(run.x) - 1)
            points = arm_points(problem.arm, run.x[k, :2])
            planned.set_data(plan_points[:, 0], plan_points[:, 1])
        actual.set_data(points[:, 0], points[:, 1])
        trail.append(points[-1])
        trace.set_data(*np.array(trail).T)
        title.set_text(f"{problem.name}: t = {t:.2f} s (real speed)")
        return planned, actual, trace, title

    animation = FuncAnimation(fig, update, frames=frames, blit=False)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=frames, unit="frame", desc=f"{path.name}", leave=False)
    try:
        animation.save(path, writer=PillowWriter(fps=fps), dpi=70,
                       progress_callback=(lambda i, n: bar.update(1)) if bar else None)
    finally:
        if bar is not None:
            bar.close()
    return path


# ---------------------------------------------------------------------- batches
def _read_batch(folder: Path):
    import csv

    with (Path(folder) / "batch.csv").open() as stream:
        return list(csv.DictReader(stream))


def _float(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("nan")


def is_unreachable(row: dict) -> bool:
    """A batch row whose goal (or start) lies outside the arm's reach."""
    return row.get("status") == "unreachable" or "outside the reachable annulus" in (row.get("error") or "")


def plot_batch(folder: Path) -> list[Path]:
    """Draw and save the views of a sweep, from ``batch.csv``: an effort map over the
    workspace for a grid of goals, and effort against duration for a duration sweep."""
    folder = Path(folder)
    rows = _read_batch(folder)
    if not rows:
        return []
    import json

    try:
        written = json.loads((folder / "batch.json").read_text())
        swept = list(written.get("swept", []))
    except (OSError, ValueError):
        written, swept = {}, list(rows[0].keys())
    local = (written.get("options") or {}).get("mode") == "local"  # --local: each goal's local optimum, not the minimum
    paths = []
    if {"goal.xy[0]", "goal.xy[1]"} <= set(swept):
        paths.append(save(plot_effort_map(rows, folder, local=local), folder / "effort_map.png"))
    if "duration" in swept:
        paths.append(save(plot_effort_duration(rows, [k for k in swept if k != "duration"]), folder / "effort_duration.png"))
    return paths


def plot_effort_map(rows, folder: Path | None = None, axes=None, local: bool = False) -> Figure:
    """Minimum effort per goal cell (``local``: each goal's local solve's, as a
    ``--local`` batch found it), per goal elbow and the better of the two. The colour
    scale spans the 2nd to 98th percentile, with arrows where values lie beyond it;
    unreachable cells are light grey, cells that did not converge are marked red."""
    rows = [r for r in rows if np.isfinite(_float(r.get("goal.xy[0]"))) and np.isfinite(_float(r.get("goal.xy[1]")))]
    elbows = sorted({r.get("goal.elbow") or "positive" for r in rows})
    xs = sorted({_float(r["goal.xy[0]"]) for r in rows})
    ys = sorted({_float(r["goal.xy[1]"]) for r in rows})
    grids, states = {}, {}
    for elbow in elbows:
        grid = np.full((len(ys), len(xs)), np.nan)
        state = np.zeros((len(ys), len(xs)))  # 0 solved, 1 unreachable, 2 failed (not converged, or its audit failed), 3 input error
        for r in rows:
            if (r.get("goal.elbow") or "positive") != elbow:
                continue
            cell = ys.index(_float(r["goal.xy[1]"])), xs.index(_float(r["goal.xy[0]"]))
            if r.get("success") == "True":
                grid[cell] = _float(r["effort"])
            else:
                state[cell] = 1 if is_unreachable(r) else 3 if r.get("status") == "input-error" else 2
        grids[elbow], states[elbow] = grid, state
    panels = [(e, grids[e], states[e]) for e in elbows]
    if len(grids) > 1:
        with np.errstate(invalid="ignore"):
            best = np.fmin(*grids.values())
        state = np.where(np.isfinite(best), 0, np.where(np.all([s == 1 for s in states.values()], axis=0), 1,
                                                        np.where(np.any([s == 2 for s in states.values()], axis=0), 2, 3)))
        panels.append(("better of the two", best, state))
    finite = np.concatenate([g[np.isfinite(g)] for _, g, _ in panels]) if panels else np.array([])
    low, high = (np.percentile(finite, 2), np.percentile(finite, 98)) if finite.size else (0.0, 1.0)
    extend = {(False, False): "neither", (True, False): "min", (False, True): "max", (True, True): "both"}[
        (bool(finite.size and finite.min() < low), bool(finite.size and finite.max() > high))
    ]
    fig, axes = _axes(axes, 1, len(panels), figsize=(5.0 * len(panels) + 1.0, 5.4), layout="constrained")
    axes = np.atleast_1d(axes)
    summary = None
    first = next((r for r in rows if r.get("success") == "True"), None)
    if first is not None and folder is not None:
        import json

        try:
            summary = json.loads((Path(folder) / first["name"] / "summary.json").read_text())
        except (OSError, ValueError):
            summary = None
    dx = (xs[1] - xs[0]) if len(xs) > 1 else 0.1
    dy = (ys[1] - ys[0]) if len(ys) > 1 else 0.1
    extent = (xs[0] - dx / 2, xs[-1] + dx / 2, ys[0] - dy / 2, ys[-1] + dy / 2)
    image = None
    for ax, (title, grid, state) in zip(axes, panels):
        ax.imshow(np.where(state == 1, 1.0, np.nan), origin="lower", extent=extent, cmap=ListedColormap(["0.88"]),
                  vmin=0, vmax=1, interpolation="nearest")
        image = ax.imshow(grid, origin="lower", extent=extent, cmap="viridis", vmin=low, vmax=high, interpolation="nearest")
        failed = np.argwhere(state == 2)
        if len(failed):
            ax.plot(np.array(xs)[failed[:, 1]], np.array(ys)[failed[:, 0]], "x", color="tab:red", ms=5, mew=1.5)
        refused_cells = np.argwhere(state == 3)
        if len(refused_cells):
            ax.plot(np.array(xs)[refused_cells[:, 1]], np.array(ys)[refused_cells[:, 0]], "s", mfc="none", color="tab:orange", ms=5, mew=1.2)
        ax.set_title(f"goal elbow: {title}" if title in ("positive", "negative") else title, fontsize=10)
        ax.set_xlabel("goal x [m]")
        ax.set_ylabel("goal y [m]")
        ax.set_aspect("equal")
        ax.plot(0, 0, "k+", ms=7, mew=1.2)  # the base, a cross: the goal at the base is a cell too
        if summary is not None and summary.get("arm"):
            l1, l2 = summary["arm"]["lengths"]
            for radius in {abs(l1 - l2), l1 + l2} - {0.0}:
                ax.add_patch(Circle((0, 0), radius, fill=False, color="0.3", lw=0.8, ls="--"))
            ax.plot(*summary["start_xy"], "o", color="tab:red", ms=7, mec="w", label="start")
    handles = [Patch(color="0.88", label="unreachable goal")]
    if any((s == 2).any() for _, _, s in panels):
        handles.append(axes[0].plot([], [], "x", color="tab:red", mew=1.5, label="failed (status in batch.csv)")[0])
    if any((s == 3).any() for _, _, s in panels):
        handles.append(axes[0].plot([], [], "s", mfc="none", color="tab:orange", mew=1.2, label="input error (error in batch.csv)")[0])
    if summary is not None:
        handles.append(axes[0].plot([], [], "o", color="tab:red", mec="w", label="start")[0])
    # below the panels: inside one it covered the cells of its corner
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=7, frameon=False)
    if image is not None and finite.size:  # no solved cell: no scale to show
        fig.colorbar(image, ax=list(axes), label=("effort" if local else "minimum effort") + "  [N^2 m^2 s]", shrink=0.8, extend=extend)
    solved = sum(r.get("success") == "True" for r in rows)
    unreachable = sum(is_unreachable(r) for r in rows)
    refused = sum(r.get("status") == "input-error" for r in rows)
    note = f"\ncolour scale: 2nd to 98th percentile (arrows: beyond it; {finite.min():.4g} to {finite.max():.4g} in all)" if finite.size else ""
    what = "Effort of each goal's local solve (a local optimum each: docs/search.md)" if local else "Minimum effort to reach each goal"
    fig.suptitle(
        f"{what}: {solved} solved, {unreachable} unreachable, "
        f"{len(rows) - solved - unreachable - refused} failed" + (f", {refused} input errors" if refused else "") + note,
        fontsize=10,
    )
    return fig


def plot_effort_duration(rows, others=(), ax=None) -> Figure:
    """Effort against duration, one line per combination of the other swept keys
    (``others``); past 10 combinations, points only and no legend."""
    fig, ax = _axes(ax, figsize=(7.0, 4.8))
    rows = [r for r in rows if np.isfinite(_float(r.get("duration"))) and r.get("success") == "True"]
    groups: dict = {}
    for r in rows:
        key = tuple((k, r.get(k, "")) for k in others)
        groups.setdefault(key, []).append((_float(r["duration"]), _float(r["effort"])))
    lines = len(groups) <= 10
    for i, (key, points) in enumerate(sorted(groups.items())):
        points.sort()
        d, e = np.array(points).T
        label = ", ".join(f"{k} = {v}" for k, v in key) or None
        ax.plot(d, e, "o-" if lines else "o", color=COLOURS[i % len(COLOURS)], ms=4, label=label if lines else None)
    ax.set_xlabel("duration [s]")
    ax.set_ylabel("effort  [N^2 m^2 s]")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    if lines and any(k for k in groups):
        ax.legend(fontsize=7)
    title = "Effort against duration"
    if not lines:
        title += f" ({len(groups)} combinations of {', '.join(others)}: points only)"
    ax.set_title(title, fontsize=10)
    return fig
